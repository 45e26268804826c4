"""The collection stage: determinism, resumption after a kill, checksums, bad input.

Tiny data sets (a few dozen block episodes in shards of 4) so the file runs in well under two
minutes on 2 cores. One embedded Ray cluster is shared by the in-process tests; the kill test
runs the stage as a subprocess (its own cluster) and SIGKILLs its whole process group.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc
import pytest
from param_files import small_collect, write_params  # tests/param_files.py

from pipeline import collect as collect_mod
from pipeline.collect import (
    CollectError,
    ShardWarning,
    collect_dataset,
    collect_local,
    episode_seed,
    prepare,
)
from pipeline.paths import REPO_ROOT
from pipeline.config import Params, ParamsError, load_params
from pipeline.data import shards as shard_io

EPISODES, PER_SHARD = 24, 4


def tiny(**collect) -> dict:
    """A small parameter set as a plain dict (block: EPISODES episodes in shards of PER_SHARD)."""
    return small_collect("default", EPISODES, PER_SHARD, 2, **collect)


def params_of(d: dict) -> Params:
    return Params.model_validate(d)


@pytest.fixture(scope="module")
def ray_cluster():
    from pipeline.runtime import init_ray, shutdown_ray

    init_ray(2)
    yield
    shutdown_ray()


@pytest.fixture(scope="module")
def reference(ray_cluster, tmp_path_factory) -> Path:
    """An uninterrupted collection of the tiny block data set."""
    out = tmp_path_factory.mktemp("ref") / "block"
    collect_dataset(params_of(tiny()), "block", out, out.parent / "metrics.json", progress=False)
    return out


def test_manifest_totals_and_metrics(reference):
    manifest = shard_io.verify(reference)
    assert manifest["complete"] is True
    assert not (reference / shard_io.PROGRESS).exists()
    assert [s["index"] for s in manifest["shards"]] == list(range(EPISODES // PER_SHARD))
    totals = manifest["totals"]
    assert totals["episodes"] == EPISODES
    assert sum(totals["episodes_per_controller"].values()) == EPISODES
    metrics = json.loads((reference.parent / "metrics.json").read_text())
    for key in ("trajectories", "env_steps", "kept_share", "success_rate", "mean_length"):
        assert metrics[key] == totals[key]
    assert set(metrics["success_rate"]) <= {"push", "pick_and_place"}
    table = shard_io.read_table(reference)
    assert len(table) == totals["rows"] == sum(s["rows"] for s in manifest["shards"])
    assert table.column("episode").to_pylist() == sorted(table.column("episode").to_pylist())


def test_shards_open_with_pyarrow_dataset(reference):
    """Plain pyarrow (no project code): schema, manifest counts, clipped actions."""
    import pyarrow.dataset as pds

    manifest = json.loads((reference / "manifest.json").read_text())
    files = sorted(str(p) for p in reference.glob("shard-*.parquet"))
    assert [Path(f).name for f in files] == [s["file"] for s in manifest["shards"]]
    dataset = pds.dataset(files, format="parquet")
    schema = dataset.schema
    obs_dim, act_dim = manifest["obs_dim"], manifest["act_dim"]
    assert schema.field("episode").type == pa.int64()
    assert schema.field("step").type == pa.int32()
    assert schema.field("observation").type == pa.list_(pa.float32(), obs_dim)
    assert schema.field("action").type == pa.list_(pa.float32(), act_dim)
    assert schema.field("controller_action").type == pa.list_(pa.float32(), act_dim)
    assert schema.field("controller").type == pa.string()
    assert schema.field("success").type == pa.bool_()
    assert schema.field("episode_seed").type == pa.int64()
    assert schema.metadata[b"reskill.schema_version"] == str(manifest["schema_version"]).encode()
    for entry, fragment in zip(manifest["shards"], dataset.get_fragments()):
        assert fragment.count_rows() == entry["rows"]
        episodes = set(fragment.to_table(columns=["episode"])["episode"].to_pylist())
        assert episodes <= set(range(*entry["episodes"]))
        assert len(episodes) == entry["stats"]["trajectories"]
    table = dataset.to_table()
    assert len(table) == manifest["totals"]["rows"]
    assert len(set(table["episode"].to_pylist())) == manifest["totals"]["trajectories"]
    actions = np.stack(table["action"].to_numpy(zero_copy_only=False))
    raw = np.stack(table["controller_action"].to_numpy(zero_copy_only=False))
    assert actions.dtype == np.float32 and actions.shape == (len(table), act_dim)
    assert np.abs(actions).max() <= 1.0 and np.abs(raw).max() <= 1.0
    assert np.any(np.abs(actions[:, :3]) == 1.0)  # saturated: clipping happened
    noise = actions - raw
    assert np.abs(noise[:, 3]).max() == 0.0  # no noise on the gripper
    assert 0 < np.abs(noise[:, :3]).max() <= tiny()["noise"]["amplitude"] + 1e-6
    # steps are 0..length-1 within each episode, in order
    steps, lengths = table["step"].to_numpy(), table["length"].to_numpy()
    starts = np.flatnonzero(steps == 0)
    assert np.array_equal(np.diff(np.append(starts, len(table))), lengths[starts])


def test_skill_windows_read_the_action_that_skills_action_target_names(reference):
    """``executed``: the noisy action that ran; ``controller``: the same steps' action before
    the noise (the DART-style label), differing from it by the Perlin noise on x, y, z only."""
    from pipeline.skills import windows as W

    executed = W.load_trajectories(reference, action_target="executed")
    controller = W.load_trajectories(reference, action_target="controller")
    assert np.array_equal(executed.obs, controller.obs)
    assert np.array_equal(executed.starts, controller.starts)
    noise = executed.act - controller.act
    assert np.abs(noise[:, :3]).max() > 0 and np.abs(noise[:, 3]).max() == 0
    assert np.abs(controller.act).max() <= 1.0


def test_independent_of_actors_and_scheduling(reference):
    """Ray actors (2, chunks of 2) and a plain in-process loop give the same episodes."""
    chunk = collect_local(params_of(tiny()), "block", 4, 8)
    table = shard_io.read_table(reference)
    mask = pc.and_(pc.greater_equal(table["episode"], 4), pc.less(table["episode"], 8))
    part = table.filter(mask)
    kept = [s for s in chunk.summaries if s["kept"]]
    assert part.column("episode_seed").unique().to_pylist() == [s["seed"] for s in kept]
    actions = np.stack(part.column("action").to_numpy(zero_copy_only=False))
    np.testing.assert_array_equal(actions, np.concatenate(chunk.actions))
    assert [s["seed"] for s in chunk.summaries] == [episode_seed(0, "block", i) for i in range(4, 8)]


def test_complete_data_set_is_not_collected_again(reference, monkeypatch):
    def no_work(*args, **kwargs):
        raise AssertionError("a complete data set was collected again")

    monkeypatch.setattr(collect_mod, "_collect_shards", no_work)
    before = shard_io.read_json(reference / shard_io.MANIFEST)
    collect_dataset(params_of(tiny()), "block", reference, progress=False)
    assert shard_io.read_json(reference / shard_io.MANIFEST) == before


def test_killed_collection_resumes_to_the_same_data(reference, tmp_path, monkeypatch):
    """SIGKILL the stage (driver, Ray and actors) after its first shards; rerun; compare."""
    # one actor in the killed run: slower, so the kill lands part-way (the data does not care)
    params_file = write_params(tmp_path, tiny(num_actors=1))
    out = tmp_path / "block"
    cmd = [sys.executable, "-m", "stages.collect", "--dataset", "block", "--no-progress",
           "--params", str(params_file), "--out", str(out), "--metrics", str(tmp_path / "m.json")]
    proc = subprocess.Popen(cmd, cwd=REPO_ROOT, start_new_session=True,
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    done_before_kill: list[dict] = []
    try:
        deadline = time.monotonic() + 90
        while time.monotonic() < deadline and proc.poll() is None:
            state = shard_io.read_json(out / shard_io.PROGRESS)
            if state and len(state["shards"]) >= 2:
                done_before_kill = state["shards"]
                break
            time.sleep(0.01)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)  # the stage's own process group: driver + Ray
        proc.wait()
    assert done_before_kill, f"the stage never wrote a shard: {proc.stderr.read().decode()[-2000:]}"
    proc.stderr.close()
    assert not (out / shard_io.MANIFEST).exists(), "the stage finished before it was killed"
    assert len(done_before_kill) < EPISODES // PER_SHARD

    inodes = {s["file"]: (out / s["file"]).stat().st_ino for s in done_before_kill}
    collected = []
    real = collect_mod._collect_shards

    def spy(params, plan, todo, *args, **kwargs):
        collected.extend(todo)
        return real(params, plan, todo, *args, **kwargs)

    monkeypatch.setattr(collect_mod, "_collect_shards", spy)
    collect_dataset(params_of(tiny()), "block", out, progress=False)

    # only the missing shards were collected; the finished ones were kept as they were
    assert not set(collected) & {s["index"] for s in done_before_kill}
    assert all((out / f).stat().st_ino == ino for f, ino in inodes.items())
    assert shard_io.read_table(out).equals(shard_io.read_table(reference))
    assert [s["sha256"] for s in shard_io.read_manifest(out)["shards"]] == [
        s["sha256"] for s in shard_io.read_manifest(reference)["shards"]
    ]


def test_corrupt_shard_is_collected_again(reference, tmp_path):
    out = tmp_path / "block"
    collect_dataset(params_of(tiny()), "block", out, progress=False)
    victim = out / shard_io.shard_name(2)
    data = bytearray(victim.read_bytes())
    data[len(data) // 2] ^= 0xFF
    victim.write_bytes(bytes(data))
    with pytest.raises(shard_io.DatasetError, match="checksum"):
        shard_io.open_dataset(out, check=True)
    with pytest.warns(ShardWarning, match="shard-00002.parquet does not match"):
        collect_dataset(params_of(tiny()), "block", out, progress=False)
    shard_io.verify(out)
    assert shard_io.read_table(out).equals(shard_io.read_table(reference))


def test_changed_parameters_start_over(reference, tmp_path):
    out = tmp_path / "block"
    collect_dataset(params_of(tiny()), "block", out, progress=False)
    # more episodes: no restart, the earlier shards stay, the new ones are added
    more = tiny()
    more["collect"]["datasets"]["block"]["episodes"] = EPISODES + PER_SHARD // 2
    collect_dataset(params_of(more), "block", out, progress=False)
    manifest = shard_io.read_manifest(out)
    assert manifest["totals"]["episodes"] == EPISODES + PER_SHARD // 2
    assert manifest["shards"][-1]["episodes"] == [EPISODES, EPISODES + PER_SHARD // 2]
    # other noise: everything is collected again
    noisier = tiny()
    noisier["noise"]["amplitude"] = 0.1
    with pytest.warns(ShardWarning, match="parameters changed"):
        collect_dataset(params_of(noisier), "block", out, progress=False)
    ref = shard_io.read_table(reference)
    new = shard_io.read_table(out)
    assert not new.column("action").equals(ref.column("action"))
    assert sorted(p.name for p in out.glob("shard-*.parquet")) == [
        shard_io.shard_name(k) for k in range(EPISODES // PER_SHARD)
    ]


def test_keep_filters(ray_cluster, tmp_path):
    d = tiny(keep_failed=False, horizon=25)
    collect_dataset(params_of(d), "block", tmp_path / "b", progress=False)
    table = shard_io.read_table(tmp_path / "b")
    assert all(table.column("success").to_pylist())
    assert min(table.column("length").to_pylist()) > 25
    manifest = shard_io.read_manifest(tmp_path / "b")
    assert manifest["totals"]["trajectories"] < EPISODES  # something was left out


def test_trajectories_run_on_past_the_first_success():
    """The data must show the controllers settle at the goal: steps_after_success more steps
    are recorded after the first success (0 = stop there), up to the time limit."""
    import pipeline.envs as envs

    lengths, first = {}, {}
    for after in (0, 7, None):
        chunk = collect_local(params_of(tiny(steps_after_success=after)), "block", 0, 8)
        lengths[after] = [s["length"] for s in chunk.summaries]
        if after == 0:
            first = dict(enumerate(lengths[0]))  # these stopped at their first success
            succeeded = [s["success"] for s in chunk.summaries]
    limit = envs.make_env("ReSkill/BlockCollect-v0").spec.max_episode_steps
    assert any(succeeded)
    for i, ok in enumerate(succeeded):
        if ok:
            assert lengths[7][i] == min(first[i] + 7, limit)
            assert lengths[None][i] == limit
        else:
            assert lengths[0][i] == lengths[7][i] == lengths[None][i] == limit


def test_carry_height_lifts_pick_and_place_and_leaves_push_episodes_alone():
    """``carry_height`` sets how high pick_and_place carries the block, drawn per episode
    after every other draw: the push episodes (same controller, noise and reset seed) do not
    change with it."""
    import pipeline.envs as envs

    z = envs.layout("ReSkill/BlockCollect-v0")["object_pos"].start + 2
    chunks = {}
    for carry in ((0.03, 0.03), (0.10, 0.12)):
        d = tiny(steps_after_success=None)
        d["collect"]["datasets"]["block"]["carry_height"] = list(carry)
        chunks[carry] = collect_local(params_of(d), "block", 0, 16)
    low, high = chunks[(0.03, 0.03)], chunks[(0.10, 0.12)]
    assert [s["controller"] for s in low.summaries] == [s["controller"] for s in high.summaries]
    lifts = {"low": [], "high": []}
    for i, summary in enumerate(low.summaries):
        a, b = low.observations[i], high.observations[i]
        if summary["controller"] == "push":
            np.testing.assert_array_equal(a, b)
        else:
            lifts["low"].append(a[:, z].max() - a[0, z])
            lifts["high"].append(b[:, z].max() - b[0, z])
    assert lifts["low"], "no pick_and_place episode among the first 16"
    # the paper's controller carries at most 3 cm (+ ~2 cm of noise); 10-12 cm carries clear 7
    assert max(lifts["low"]) < 0.06
    assert np.median(lifts["high"]) > 0.07


# ---------------------------------------------------------------------------------------------
# bad input stops before Ray starts, naming the parameter
# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "edit, name, message",
    [
        (lambda d: d["collect"]["datasets"]["block"].update(env="ReSkill/Nope-v0"), "block",
         r"collect\.datasets\.block\.env = 'ReSkill/Nope-v0': unknown env"),
        (lambda d: d["collect"]["datasets"]["block"].update(controllers={"hook": 1.0}), "block",
         r"'hook' does not apply to ReSkill/BlockCollect-v0"),
        (lambda d: d["collect"].update(horizon=50), "block", r"collect\.horizon = 50"),
        (lambda d: d["noise"].update(channels=[True, True, True]), "block", r"noise\.channels"),
        (lambda d: None, "tower", r"collect\.datasets has no data set 'tower'"),
        (lambda d: d["collect"]["datasets"]["hook"].update(carry_height=[0.1, 0.1]), "hook",
         r"collect\.datasets\.hook\.carry_height = \[0\.1, 0\.1\]: only pick_and_place"),
    ],
)
def test_bad_input_stops_before_ray(edit, name, message, monkeypatch, tmp_path):
    import pipeline.runtime

    def no_ray(*args, **kwargs):
        raise AssertionError("Ray was started")

    monkeypatch.setattr(pipeline.runtime, "init_ray", no_ray)
    d = tiny()
    edit(d)
    with pytest.raises(CollectError, match=message):
        collect_dataset(params_of(d), name, tmp_path / "x", progress=False)
    assert not (tmp_path / "x").exists()


def test_unknown_controller_is_a_parameter_error():
    d = tiny()
    d["collect"]["datasets"]["block"]["controllers"] = {"wave": 1.0}
    with pytest.raises(ValueError, match=r"collect\.datasets\.block\.controllers\.wave"):
        params_of(d)


def test_carry_height_must_be_an_interval(tmp_path):
    d = tiny()
    d["collect"]["datasets"]["block"]["carry_height"] = [0.1, 0.05]
    with pytest.raises(ParamsError, match=r"collect\.datasets\.block\.carry_height = "
                       r"\[0\.1, 0\.05\]: .*low must not exceed high"):
        load_params(write_params(tmp_path, d))


def test_no_trajectories_requested_is_a_parameter_error(tmp_path):
    d = tiny()
    d["collect"]["datasets"]["block"]["episodes"] = 0
    with pytest.raises(ValueError, match=r"collect\.datasets\.block\.episodes"):
        params_of(d)
    path = write_params(tmp_path, d)
    with pytest.raises(ParamsError, match=r"collect\.datasets\.block\.episodes = 0"):
        load_params(path)
    # the stage: exit status 2 and the message, within a second or two (no Ray start)
    started = time.monotonic()
    proc = subprocess.run(
        [sys.executable, "-m", "stages.collect", "--dataset", "block", "--params", str(path)],
        cwd=REPO_ROOT, capture_output=True, text=True, timeout=60,
    )
    assert proc.returncode == 2
    assert "collect.datasets.block.episodes" in proc.stderr
    assert time.monotonic() - started < 20


def test_prepare_reads_the_env(tmp_path):
    plan = prepare(params_of(tiny()), "block")
    assert (plan.act_dim, plan.max_steps, plan.n_shards) == (4, 50, EPISODES // PER_SHARD)
    assert plan.shard_range(plan.n_shards - 1) == (EPISODES - PER_SHARD, EPISODES)
