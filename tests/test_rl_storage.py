"""The trial folders' storage (``pipeline.rl.sweep.storage``) on a local path standing in for NFS
or a bucket: what a trial pushes, a node pulls and the driver mirrors, and what a kill leaves."""

from __future__ import annotations

import json
import tempfile
from pathlib import Path

import pytest

from pipeline.rl.sweep.storage import (
    CHECKPOINT_POINTER,
    STORAGE_ENV,
    StorageError,
    TrialStore,
    mirror_trial,
    storage_uri,
)
from pipeline.rl.sweep.trial_files import CHECKPOINT_DIR, POLICY_DIR, RESULT_FILE, TRIAL_FILE


def files(root: Path) -> dict[str, bytes]:
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*"))
            if p.is_file()}


def checkpoint(workdir: Path, iteration: int) -> None:
    """A stand-in for ``_save_checkpoint``'s folder: the state and one weights file."""
    target = workdir / CHECKPOINT_DIR
    target.mkdir(parents=True, exist_ok=True)
    (target / "trial_state.json").write_text(json.dumps({"iteration": iteration}))
    (target / "algorithm").mkdir(exist_ok=True)
    (target / "algorithm" / "weights.pt").write_bytes(bytes([iteration]) * 64)


@pytest.fixture
def store(tmp_path, monkeypatch) -> TrialStore:
    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path))  # scratch folders below the test's
    return TrialStore.of(tmp_path / "run", str(tmp_path / "storage"), "slippery_push", "ppo", 0)


def test_the_storage_comes_from_the_environment_and_bad_values_are_named():
    assert storage_uri({}) is None
    assert storage_uri({STORAGE_ENV: "  "}) is None
    assert storage_uri({STORAGE_ENV: "/mnt/reskill/"}) == "/mnt/reskill"
    assert storage_uri({STORAGE_ENV: "file:///mnt/reskill"}) == "file:///mnt/reskill"
    with pytest.raises(StorageError, match=f"{STORAGE_ENV}='runs/shared': a relative path"):
        storage_uri({STORAGE_ENV: "runs/shared"})
    with pytest.raises(StorageError, match=f"{STORAGE_ENV}='nosuch://x'.*pyarrow"):
        storage_uri({STORAGE_ENV: "nosuch://x"})


def test_without_storage_the_trial_works_in_its_run_folder(tmp_path):
    local = TrialStore.of(tmp_path / "run", None, "slippery_push", "ppo", 3)
    workdir = local.open_workdir()
    assert workdir == tmp_path / "run" / "trials" / "ppo" / "seed-3" and workdir.is_dir()
    checkpoint(workdir, 1)
    local.push_checkpoint(workdir, 1)
    local.close_workdir(workdir)
    assert workdir.is_dir() and not (tmp_path / "storage").exists()


def test_a_node_resumes_from_the_last_pushed_checkpoint_and_the_driver_mirrors_it(store, tmp_path):
    first = store.open_workdir(tmp_path / "node-a")
    assert first.parent == tmp_path / "node-a" and not any(first.iterdir())  # new: empty scratch
    (first / TRIAL_FILE).write_text('{"fingerprint": "f"}')
    store.push_files(first, TRIAL_FILE)
    for iteration in (1, 2):
        checkpoint(first, iteration)
        store.push_checkpoint(first, iteration)
    store.close_workdir(first)
    assert not first.exists()

    stored = tmp_path / "storage" / "rl" / "slippery_push" / "trials" / "ppo" / "seed-0"
    assert len([p for p in stored.iterdir() if p.name.startswith("checkpoint-")]) == 1
    second = store.open_workdir()  # another node, after the first was lost
    assert files(second) == {
        TRIAL_FILE: b'{"fingerprint": "f"}',
        f"{CHECKPOINT_DIR}/trial_state.json": b'{"iteration": 2}',
        f"{CHECKPOINT_DIR}/algorithm/weights.pt": bytes([2]) * 64}
    assert store.read_json(RESULT_FILE) is None

    (second / POLICY_DIR).mkdir()
    (second / POLICY_DIR / "policy.json").write_text("{}")
    (second / RESULT_FILE).write_text('{"evaluations": []}')
    store.push_finished(second)
    assert store.read_json(RESULT_FILE) == {"evaluations": []}
    # finished: the checkpoint goes, here and in the storage
    assert not (second / CHECKPOINT_DIR).exists()
    assert sorted(p.name for p in stored.iterdir()) == [POLICY_DIR, RESULT_FILE, TRIAL_FILE]
    expected = files(second)
    store.close_workdir(second)

    planned = {"dir": store.local, "storage": store.remote, "fingerprint": "f"}
    mirror_trial(planned)
    assert files(Path(store.local)) == expected  # a local trial folder's layout
    (Path(store.local) / "marker").write_text("kept")
    mirror_trial(planned)  # already the trial's: left as it is
    assert (Path(store.local) / "marker").exists()
    mirror_trial({**planned, "fingerprint": "g"})  # another trial's: replaced
    assert files(Path(store.local)) == expected


def test_a_kill_while_pushing_a_checkpoint_leaves_the_previous_one_whole(store, tmp_path):
    workdir = store.open_workdir()
    checkpoint(workdir, 1)
    store.push_checkpoint(workdir, 1)
    stored = tmp_path / "storage" / "rl" / "slippery_push" / "trials" / "ppo" / "seed-0"
    # iteration 2's files half copied, the pointer not yet swapped: what a kill leaves
    (stored / "checkpoint-000002-dead").mkdir()
    (stored / "checkpoint-000002-dead" / "trial_state.json").write_text('{"iter')
    resumed = store.open_workdir()
    assert json.loads((resumed / CHECKPOINT_DIR / "trial_state.json").read_text()) == {
        "iteration": 1}
    # the next push clears the leftovers
    checkpoint(resumed, 2)
    store.push_checkpoint(resumed, 2)
    names = sorted(p.name for p in stored.iterdir())
    pointed = json.loads((stored / CHECKPOINT_POINTER).read_text())["dir"]
    assert names == sorted([CHECKPOINT_POINTER, pointed]) and pointed.startswith("checkpoint-000002")


def test_clearing_a_trial_removes_its_stored_folder_and_its_mirror(store):
    workdir = store.open_workdir()
    (workdir / TRIAL_FILE).write_text("{}")
    store.push_files(workdir, TRIAL_FILE)
    Path(store.local).mkdir(parents=True)
    assert store.exists()
    store.clear()
    assert not store.exists() and not Path(store.local).exists()
    assert store.read_json(TRIAL_FILE) is None


def test_a_trial_finished_in_the_run_folder_and_absent_from_the_storage_counts_as_finished(store):
    local = Path(store.local)
    local.mkdir(parents=True)
    (local / TRIAL_FILE).write_text('{"fingerprint": "f"}')
    assert not store.mirror_holds("f")  # not finished yet
    (local / RESULT_FILE).write_text('{"evaluations": []}')
    assert store.mirror_holds("f") and not store.mirror_holds("g")
    workdir = store.open_workdir()
    (workdir / TRIAL_FILE).write_text('{"fingerprint": "g"}')
    store.push_files(workdir, TRIAL_FILE)
    assert not store.mirror_holds("f")  # the storage has the trial: it decides


def test_the_rl_stage_refuses_a_bad_storage_before_any_work(monkeypatch, capsys):
    from stages.rl import main

    monkeypatch.setenv(STORAGE_ENV, "relative/folder")
    assert main(["--task", "slippery_push"]) == 2
    err = capsys.readouterr().err
    assert f"{STORAGE_ENV}='relative/folder': a relative path" in err
