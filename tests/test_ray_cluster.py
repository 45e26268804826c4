"""The pipeline's Ray stages on a real two-node Ray cluster, joined through ``RAY_ADDRESS``.

Two ``ray start`` nodes of one CPU each on 127.0.0.1 (tests/ray_cluster.py: free ports, a short
temp dir, a generated auth token, stopped by the pids they started, never ``ray stop``). The
stage runs as a subprocess that joins the cluster through ``RAY_ADDRESS``; its two actors need a
CPU each, so they can only run on different nodes; the GCS actor table (asked after the stage)
must place them on both, and each node's own log dir must hold an EpisodeRunner worker log.
The data set must equal the one the same command collects on its own embedded cluster:
episodes are seeded by index, not by placement.

The RL drill (``rl@slippery_push`` at the smoke scale, in a copy of the checkout) runs on a
cluster whose worker node is another machine as far as files go: it runs in its own user, mount
and PID namespaces, where the copy's path shows a copy of the code alone (no data, models, runs,
results: what a node's image holds); skipped, with the reason, where the kernel does not allow
that. The trials keep their folders in storage both nodes see (``RESKILL_RL_STORAGE``, a folder
standing in for NFS or a bucket). The sweep's records must equal the same sweep's run locally,
its outputs must have a local run's shape, and the driver must log every trial into the copy's
MLflow store. Then the worker node is killed while one of its trials is between checkpoints:
that trial must resume on the head from its last checkpoint, with nothing lost or repeated.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import pytest
from param_files import small_collect, write_params  # tests/param_files.py
from ray_cluster import ISOLATED_RESOURCE, LocalRayCluster, isolation_unavailable  # tests/ray_cluster.py
from repo_copy import copy_checkout, run, stage_env  # tests/repo_copy.py

from pipeline.paths import REPO_ROOT
from pipeline.config import load_params
from pipeline.data import shards as shard_io

EPISODES, PER_SHARD, PER_TASK = 40, 20, 5

pytestmark = [pytest.mark.slow, pytest.mark.timeout(300)]


def smoke_params(directory: Path) -> Path:
    """The smoke scale with a tiny block data set, as a parameter file (+ an empty overlay)."""
    return write_params(directory, small_collect("smoke", EPISODES, PER_SHARD, PER_TASK))


def run_collect(params_file: Path, out: Path, env: dict[str, str]) -> dict:
    cmd = [sys.executable, "-m", "stages.collect", "--dataset", "block", "--no-progress",
           "--params", str(params_file), "--out", str(out / "data"),
           "--metrics", str(out / "m.json")]
    proc = subprocess.run(cmd, cwd=REPO_ROOT, env=env, capture_output=True, text=True,
                          timeout=180, check=False)
    assert proc.returncode == 0, f"stage failed ({proc.returncode}):\n{proc.stderr[-4000:]}"
    return json.loads(proc.stdout)


@pytest.fixture
def embedded_reference(tmp_path) -> Path:
    """The same command without RAY_ADDRESS: its own embedded cluster (run before the cluster
    starts, so the two do not share the 2 cores)."""
    out = tmp_path / "embedded"
    env = {k: v for k, v in os.environ.items() if k != "RAY_ADDRESS"}
    result = run_collect(smoke_params(tmp_path), out, env)
    assert result["episodes"] == EPISODES
    return out / "data"


def running(c: LocalRayCluster):
    """Start ``c``, yield it, stop it; then every process it started must be gone."""
    try:
        c.start()
        yield c
    finally:
        left = c.stop()
        strays = c.strays()
        started = sorted(c.all_pids())
    assert started, "the fixture tracked no processes"
    assert not left, f"processes of the test cluster still alive: {left}"
    assert not strays, f"processes naming the cluster's temp dir still alive: {strays}"
    assert not Path(c.root).exists()


@pytest.fixture
def cluster():
    yield from running(LocalRayCluster(num_nodes=2, cpus_per_node=1))


ACTOR_QUERY = """
import json, sys, ray
from ray._private import state
ray.init(logging_level="ERROR")
print("ACTORS", json.dumps([
    {"id": a["ActorID"], "class": a["ActorClassName"], "node_id": a["Address"]["NodeID"],
     "state": a["State"], "restarts": a.get("NumRestarts")}
    for a in state.actors().values()
    if sys.argv[1] == "*" or a["ActorClassName"] == sys.argv[1]
]))
"""


def actors(cluster: LocalRayCluster, class_name: str) -> list[dict]:
    """The actors of one class (``*``: all) as the GCS actor table records them (dead actors
    stay listed). Ray's state API (ray.util.state) would be the public way, but it goes through
    the dashboard, which these nodes do not run (--include-dashboard=false)."""
    proc = subprocess.run([sys.executable, "-c", ACTOR_QUERY, class_name], env=cluster.env(),
                          capture_output=True, text=True, timeout=60, check=False)
    lines = [ln for ln in proc.stdout.splitlines() if ln.startswith("ACTORS ")]
    assert lines, f"actor query failed ({proc.returncode}):\n{proc.stderr[-3000:]}"
    return json.loads(lines[-1][len("ACTORS "):])


def actor_logs(node) -> list[Path]:
    """The node's worker log files that belong to an EpisodeRunner actor process (Ray writes
    the actor's class name at the top of its worker's log)."""
    return [f for f in node.temp_dir.glob("session_*/logs/worker-*")
            if ":actor_name:EpisodeRunner" in f.read_text(errors="replace")]


def test_collect_on_two_node_cluster_equals_embedded(embedded_reference, cluster, tmp_path):
    nodes = cluster.wait_for_nodes(2, timeout=30)
    node_ids = {n["node_id"] for n in nodes}
    assert len(node_ids) == 2 and all(n["cpus"] == 1 for n in nodes), nodes

    out = tmp_path / "cluster"
    result = run_collect(smoke_params(tmp_path / "p"), out, cluster.env(join=True))

    manifest = shard_io.verify(out / "data")
    assert manifest["complete"] is True
    assert manifest["totals"]["episodes"] == result["episodes"] == EPISODES
    assert [s["episodes"] for s in manifest["shards"]] == [[0, PER_SHARD], [PER_SHARD, EPISODES]]
    assert json.loads((out / "m.json").read_text())["episodes"] == EPISODES

    # where the work ran: the GCS's record of the stage's actors, and each node's own logs
    runners = actors(cluster, "EpisodeRunner")
    assert len(runners) == 2, runners
    actor_nodes = {a["node_id"] for a in runners}
    assert actor_nodes == node_ids, f"actors on {actor_nodes}, cluster nodes {node_ids}"
    assert all(a["state"] == "DEAD" for a in runners), runners  # ray.kill at the stage's end
    for node in cluster.nodes:
        assert actor_logs(node), f"no EpisodeRunner worker log under {node.name}'s temp dir"

    # same data, whatever cluster collected it
    assert shard_io.read_table(out / "data").equals(shard_io.read_table(embedded_reference))
    assert [s["sha256"] for s in manifest["shards"]] == [
        s["sha256"] for s in shard_io.read_manifest(embedded_reference)["shards"]
    ]


RL_TASK = "slippery_push"
TRIAL_ACTOR_CLASS = "ImplicitFunc"  # the actor class of a Tune function trainable
CANNOT_ISOLATE = isolation_unavailable()
needs_isolation = pytest.mark.skipif(CANNOT_ISOLATE is not None,
                                     reason=f"no node without the checkout: {CANNOT_ISOLATE}")
LOST_NODE_DETECTION = {"RAY_health_check_period_ms": "500", "RAY_health_check_timeout_ms": "1000",
                       "RAY_health_check_failure_threshold": "3"}
"""The head's GCS declares a silent node dead after ~2 s instead of Ray's ~30 s."""
TIMINGS = ("wall_s", "eval_s")
"""Evaluation record keys that measure time, not what was learnt."""


DRILL_METHODS = ["reskill", "bc_finetune", "reskill_sac"]
"""The drill's sweep: the hierarchy with its PPO levels, a method that reads an input file of its
own (the BC policy), and an off-policy one."""


@pytest.fixture(scope="module")
def smoke_skills(tmp_path_factory) -> Path:
    """A copy of the checkout at the smoke scale with its block skill model and BC policy trained
    (on an embedded cluster, before any cluster starts), ready for ``rl@slippery_push``."""
    repo = copy_checkout(tmp_path_factory.mktemp("smoke-skills"))
    python = sys.executable
    run([python, "-m", "pipeline.config", "set-scale", "smoke"], repo, timeout=60)
    run([python, "-m", "stages.collect", "--dataset", "block", "--no-progress"], repo, timeout=180)
    run([python, "-m", "stages.skills", "--dataset", "block", "--no-progress"], repo, timeout=300)
    run([python, "-m", "stages.bc", "--dataset", "block", "--no-progress"], repo, timeout=300)
    return repo


def sweep_of(repo: Path, method_seeds: dict[str, list[int]], env_steps: int | None = None) -> None:
    """Make the copy's RL sweep these methods x seeds (and ``env_steps`` per trial)."""
    import yaml

    base = yaml.safe_load((repo / "params.yaml").read_text())
    base["rl"].update(methods=list(method_seeds), method_seeds=method_seeds)
    (repo / "params.yaml").write_text(yaml.safe_dump(base))
    if env_steps is not None:
        overlay = repo / "params" / "smoke.yaml"
        smoke = yaml.safe_load(overlay.read_text())
        smoke["rl"]["env_steps"] = env_steps
        overlay.write_text(yaml.safe_dump(smoke))


@pytest.fixture
def smoke_skills_repo(smoke_skills, tmp_path) -> Path:
    """This test's own copy of ``smoke_skills``, sweeping ``DRILL_METHODS`` at one seed."""
    repo = tmp_path / "repo"
    shutil.copytree(smoke_skills, repo, symlinks=True)
    sweep_of(repo, {method: [0] for method in DRILL_METHODS})
    return repo


@pytest.fixture
def isolated_cluster(smoke_skills_repo, tmp_path):
    """A head (the driver's machine: it sees the copy) and a worker node on which the copy's path
    holds the code alone, 1 CPU each."""
    image = copy_checkout(tmp_path / "node-image")
    yield from running(LocalRayCluster(num_nodes=2, cpus_per_node=1,
                                       hidden={smoke_skills_repo: image},
                                       head_env=LOST_NODE_DETECTION))


@pytest.fixture
def local_sweep(smoke_skills_repo, tmp_path) -> Path:
    """The same sweep run locally (embedded cluster, folders in place), in a copy of the copy,
    before any cluster starts."""
    local = tmp_path / "local"
    shutil.copytree(smoke_skills_repo, local, symlinks=True)
    run([sys.executable, "-m", "stages.rl", "--task", RL_TASK], local, timeout=480)
    return local


SEES_QUERY = """
import json, sys, ray
ray.init(logging_level="ERROR")
@ray.remote(num_cpus=0, resources={sys.argv[1]: 0.01})
def sees(paths):
    import os
    return {p: os.path.exists(p) for p in paths}
print("SEES", json.dumps(ray.get(sees.remote(sys.argv[2:]))))
"""


def isolated_node_sees(cluster: LocalRayCluster, paths: list[Path]) -> dict[str, bool]:
    """Which of ``paths`` exist for a task on the isolated node."""
    proc = subprocess.run([sys.executable, "-c", SEES_QUERY, ISOLATED_RESOURCE, *map(str, paths)],
                          env=cluster.env(), capture_output=True, text=True, timeout=60,
                          check=False)
    lines = [ln for ln in proc.stdout.splitlines() if ln.startswith("SEES ")]
    assert lines, f"query on the isolated node failed ({proc.returncode}):\n{proc.stderr[-3000:]}"
    return json.loads(lines[-1][len("SEES "):])


def cluster_env(cluster: LocalRayCluster, storage: Path) -> dict[str, str]:
    return stage_env(RESKILL_RL_STORAGE=str(storage),
                     **{k: v for k, v in cluster.env(join=True).items() if k.startswith("RAY_")})


def tree(root: Path) -> set[str]:
    """The files below ``root``, relative."""
    return {str(p.relative_to(root)) for p in root.rglob("*") if p.is_file()}


def without_timings(records: list[dict]) -> list[dict]:
    return [{k: v for k, v in r.items() if k not in TIMINGS} for r in records]


@needs_isolation
@pytest.mark.timeout(900)
def test_rl_sweep_through_a_node_without_the_checkout_equals_the_local_run(
        local_sweep, smoke_skills_repo, isolated_cluster, tmp_path):
    import mlflow

    repo, cluster = smoke_skills_repo, isolated_cluster
    nodes = cluster.wait_for_nodes(2, timeout=30)
    isolated = {n["node_id"] for n in nodes if n["isolated"]}
    assert len(isolated) == 1, nodes
    # the worker node has the code, not the driver's files
    seen = isolated_node_sees(cluster, [repo / "params.yaml", repo / "pipeline",
                                        repo / "models", repo / "data"])
    assert seen == {str(repo / "params.yaml"): True, str(repo / "pipeline"): True,
                    str(repo / "models"): False, str(repo / "data"): False}, seen

    storage = tmp_path / "storage"
    run([sys.executable, "-m", "stages.rl", "--task", RL_TASK], repo, timeout=600,
        env=cluster_env(cluster, storage))

    # the same records as the local run, and outputs of the same shape
    records = json.loads((repo / "results" / f"{RL_TASK}.json").read_text())
    expected = json.loads((local_sweep / "results" / f"{RL_TASK}.json").read_text())
    assert without_timings(records) == without_timings(expected)
    for output in (f"runs/rl/{RL_TASK}/trials", f"models/rl/{RL_TASK}",
                   f"results/videos/{RL_TASK}"):
        assert tree(repo / output) == tree(local_sweep / output), output
    assert (json.loads((repo / "metrics" / f"rl-{RL_TASK}.json").read_text()).keys()
            == json.loads((local_sweep / "metrics" / f"rl-{RL_TASK}.json").read_text()).keys())

    # the trials ran on both nodes, at least one on the node without the checkout
    params = load_params(repo / "params.yaml")
    planned = {(m, s) for m in params.rl.methods for s in params.rl.seeds_of(m)}
    assert planned == {(m, 0) for m in DRILL_METHODS}
    trials = actors(cluster, TRIAL_ACTOR_CLASS)
    assert {a["node_id"] for a in trials} == {n["node_id"] for n in nodes}, trials
    ran_on = {(m, s): json.loads((repo / "runs" / "rl" / RL_TASK / "trials" / m / f"seed-{s}"
                                  / "result.json").read_text())["started_on"]
              for m, s in planned}
    assert any(starts[0]["node"] in isolated for starts in ran_on.values()), ran_on

    # and the driver logged them into the copy's store, one run per trial, with its artifacts
    client = mlflow.MlflowClient(tracking_uri=f"sqlite:///{repo / 'mlflow.db'}")
    experiment = client.get_experiment_by_name(f"rl-{RL_TASK}")
    assert experiment is not None
    runs = client.search_runs([experiment.experiment_id])
    assert {(r.data.tags["method"], int(r.data.tags["seed"])) for r in runs} == planned
    for r in runs:
        assert r.data.tags["task"] == RL_TASK and "skill_model_sha256" in r.data.tags
        assert 0.0 <= r.data.metrics["eval_success_rate"] <= 1.0
        assert r.info.status == "FINISHED"
        assert "policy" in {a.path for a in client.list_artifacts(r.info.run_id)}


KILL_ITERATIONS = 12
"""Iterations of each trial of the lost-node drill (a checkpoint after each)."""


def stored_state(storage: Path, method: str, seed: int) -> dict | None:
    """The trial state of the last checkpoint in the storage (None before the first)."""
    folder = storage / "rl" / RL_TASK / "trials" / method / f"seed-{seed}"
    try:
        pointer = json.loads((folder / "checkpoint.json").read_text())
        return json.loads((folder / pointer["dir"] / "trial_state.json").read_text())
    except (OSError, ValueError):
        return None


@needs_isolation
@pytest.mark.timeout(900)
def test_a_trial_on_a_lost_node_resumes_on_another_from_its_last_checkpoint(
        smoke_skills_repo, isolated_cluster, tmp_path):
    import mlflow

    repo, cluster = smoke_skills_repo, isolated_cluster
    # two ppo trials (one per node) of KILL_ITERATIONS iterations each
    per_iteration = load_params(repo / "params.yaml").rl.task_steps_per_iteration
    sweep_of(repo, {"ppo": [0, 1]}, env_steps=KILL_ITERATIONS * per_iteration)
    nodes = cluster.wait_for_nodes(2, timeout=30)
    isolated = next(n["node_id"] for n in nodes if n["isolated"])
    storage = tmp_path / "storage"
    scratch_before = set(Path(tempfile.gettempdir()).glob("reskill-*-seed-*"))
    log = tmp_path / "stage.log"
    with open(log, "wb") as out:
        stage = subprocess.Popen([sys.executable, "-m", "stages.rl", "--task", RL_TASK], cwd=repo,
                                 env=cluster_env(cluster, storage), stdout=out,
                                 stderr=subprocess.STDOUT)
    try:
        # wait until a trial on the isolated node has a checkpoint and more to do, then lose it
        deadline, victim = time.monotonic() + 400, None
        while victim is None and time.monotonic() < deadline and stage.poll() is None:
            for seed in (0, 1):
                state = stored_state(storage, "ppo", seed)
                if (state and state["started_on"][-1]["node"] == isolated
                        and 2 <= state["iteration"] <= KILL_ITERATIONS - 3):
                    victim = (seed, state["iteration"])
            time.sleep(0.1)
        assert victim is not None, f"no trial checkpointed on the isolated node:\n{log.read_text()[-4000:]}"
        cluster.kill_node(next(n for n in cluster.nodes if n.isolated))
        stage.wait(timeout=600)
    finally:
        if stage.poll() is None:
            stage.kill()
            stage.wait()
    assert stage.returncode == 0, log.read_text()[-6000:]

    seed, killed_after = victim
    folder = repo / "runs" / "rl" / RL_TASK / "trials" / "ppo" / f"seed-{seed}"
    result = json.loads((folder / "result.json").read_text())
    # resumed from a checkpoint at or after the one seen, on the head
    (resumed_at,) = result["resumed_at_iterations"]
    assert killed_after <= resumed_at < KILL_ITERATIONS, result["resumed_at_iterations"]
    assert [s["node"] == isolated for s in result["started_on"]] == [True, False]
    # nothing lost or repeated: one evaluation per iteration, in order, in the records and MLflow
    steps = [e["env_steps"] for e in result["evaluations"]]
    assert len(steps) == KILL_ITERATIONS and steps == sorted(set(steps)), steps
    records = json.loads((repo / "results" / f"{RL_TASK}.json").read_text())
    assert [r["env_steps"] for r in records if r["seed"] == seed] == steps
    assert sorted({r["seed"] for r in records}) == [0, 1]
    client = mlflow.MlflowClient(tracking_uri=f"sqlite:///{repo / 'mlflow.db'}")
    experiment = client.get_experiment_by_name(f"rl-{RL_TASK}")
    (run_of_victim,) = client.search_runs([experiment.experiment_id],
                                          filter_string=f"tags.seed = '{seed}'")
    history = client.get_metric_history(run_of_victim.info.run_id, "eval_success_rate")
    assert sorted(m.step for m in history) == [int(s) for s in steps]
    assert run_of_victim.info.status == "FINISHED"
    # no scratch folder outlives its trial outside the nodes' Ray session dirs
    assert set(Path(tempfile.gettempdir()).glob("reskill-*-seed-*")) == scratch_before
    # a finished trial keeps no checkpoint, in the storage or its mirror
    stored = storage / "rl" / RL_TASK / "trials" / "ppo" / f"seed-{seed}"
    assert not [p for p in stored.iterdir() if p.name.startswith("checkpoint")]
    assert not (folder / "checkpoint").exists()
