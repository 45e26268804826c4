"""The pipeline's Ray stages on a real two-node Ray cluster, joined through ``RAY_ADDRESS``.

Two ``ray start`` nodes of one CPU each on 127.0.0.1 (tests/ray_cluster.py: free ports, a short
temp dir, a generated auth token, stopped by the pids they started, never ``ray stop``). The
stage runs as a subprocess that joins the cluster through ``RAY_ADDRESS``; its two actors need a
CPU each, so they can only run on different nodes; the GCS actor table (asked after the stage)
must place them on both, and each node's own log dir must hold an EpisodeRunner worker log.
The data set must equal the one the same command collects on its own embedded cluster:
episodes are seeded by index, not by placement.

The RL smoke sweep (``rl@slippery_push``) then runs in a copy of the checkout against the same
kind of cluster: its Tune trials (1 CPU each) land on both nodes, and the driver logs every trial
into the copy's MLflow store.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
from param_files import small_collect, write_params  # tests/param_files.py
from ray_cluster import LocalRayCluster  # tests/ray_cluster.py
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


@pytest.fixture
def cluster():
    c = LocalRayCluster(num_nodes=2, cpus_per_node=1)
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


@pytest.fixture
def smoke_skills_repo(tmp_path) -> Path:
    """A copy of the checkout at the smoke scale with its block skill model and BC policy trained
    (on an embedded cluster, before the two nodes start), ready for ``rl@slippery_push``."""
    repo = copy_checkout(tmp_path / "repo")
    python = sys.executable
    run([python, "-m", "pipeline.config", "set-scale", "smoke"], repo, timeout=60)
    run([python, "-m", "stages.collect", "--dataset", "block", "--no-progress"], repo, timeout=180)
    run([python, "-m", "stages.skills", "--dataset", "block", "--no-progress"], repo, timeout=300)
    run([python, "-m", "stages.bc", "--dataset", "block", "--no-progress"], repo, timeout=300)
    return repo


@pytest.mark.timeout(600)
def test_rl_smoke_sweep_on_two_node_cluster_lands_in_mlflow(smoke_skills_repo, cluster):
    import mlflow

    repo = smoke_skills_repo
    nodes = cluster.wait_for_nodes(2, timeout=30)
    join = stage_env(**{k: v for k, v in cluster.env(join=True).items()
                        if k.startswith("RAY_")})
    run([sys.executable, "-m", "stages.rl", "--task", RL_TASK], repo, timeout=480, env=join)

    params = load_params(repo / "params.yaml")
    expected = {(m, s) for m in params.rl.methods for s in params.rl.seeds_of(m)}
    records = json.loads((repo / "results" / f"{RL_TASK}.json").read_text())
    assert {(r["method"], r["seed"]) for r in records} == expected

    # the trials ran on the cluster, on both of its 1-CPU nodes: one trial process per trial, or
    # with rl.reuse_trial_processes (the smoke scale's) at least one per node, reused
    trials = actors(cluster, TRIAL_ACTOR_CLASS)
    if params.rl.reuse_trial_processes:
        assert len(nodes) <= len(trials) <= len(expected), actors(cluster, "*")
    else:
        assert len(trials) == len(expected), actors(cluster, "*")
    assert {a["node_id"] for a in trials} == {n["node_id"] for n in nodes}, trials

    # and the driver logged them into the copy's store, one run per trial
    client = mlflow.MlflowClient(tracking_uri=f"sqlite:///{repo / 'mlflow.db'}")
    experiment = client.get_experiment_by_name(f"rl-{RL_TASK}")
    assert experiment is not None
    runs = client.search_runs([experiment.experiment_id])
    assert {(r.data.tags["method"], int(r.data.tags["seed"])) for r in runs} == expected
    for r in runs:
        assert r.data.tags["task"] == RL_TASK and "skill_model_sha256" in r.data.tags
        assert 0.0 <= r.data.metrics["eval_success_rate"] <= 1.0
        assert r.info.status == "FINISHED"
