"""Corrupt or missing inputs stop a stage before Ray starts: exit code 2, the file named, what is
wrong with it (docs/reliability.md)."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch

from pipeline.config import load_params

TASK = "slippery_push"


@pytest.fixture(autouse=True)
def no_ray_yet():
    """Each test asserts the stage did not start Ray: an earlier test's Ray must not count."""
    import ray

    if ray.is_initialized():
        ray.shutdown()


@pytest.fixture
def skill_model(tmp_path) -> Path:
    from pipeline.skills.model import SkillModel, model_config

    torch.manual_seed(0)
    return SkillModel(model_config(load_params().skills, 28, 4)).save(tmp_path / "skill_model.pt")


def run_rl_stage(monkeypatch, model: Path, capsys) -> tuple[int, str]:
    """``python -m stages.rl --task slippery_push`` in this process, reading ``model``; only
    the reskill methods, so that no BC policy is needed."""
    import ray

    import pipeline.rl.stage as stage
    from pipeline.config import Params
    from stages.rl import main

    raw = load_params().model_dump(mode="json")
    raw["rl"].update(methods=["reskill"], method_seeds={})
    monkeypatch.setattr(stage, "skill_model_path", lambda params, task: model)
    monkeypatch.setattr("stages.rl.load_or_exit", lambda path: Params.model_validate(raw))
    code = main(["--task", TASK])
    assert not ray.is_initialized(), "Ray started before the bad input was found"
    return code, capsys.readouterr().err


def test_a_truncated_skill_model_is_named_before_ray_starts(skill_model, monkeypatch, capsys):
    skill_model.write_bytes(skill_model.read_bytes()[:5000])
    code, err = run_rl_stage(monkeypatch, skill_model, capsys)
    assert code == 2
    assert f"{skill_model}: not a usable skill model" in err and "dvc repro skills@block" in err


def test_a_bit_flipped_skill_model_is_named_before_ray_starts(skill_model, monkeypatch, capsys):
    data = bytearray(skill_model.read_bytes())
    data[len(data) // 2] ^= 0x10  # inside the flow's weights, the bulk of the file
    skill_model.write_bytes(bytes(data))
    code, err = run_rl_stage(monkeypatch, skill_model, capsys)
    assert code == 2 and f"{skill_model}: not a usable skill model" in err
    assert "corrupt" in err


def test_a_skill_model_of_another_format_version_is_named(skill_model, monkeypatch, capsys):
    blob = torch.load(skill_model, weights_only=True)
    torch.save(dict(blob, format_version=1), skill_model)  # before SPiRL's Gaussian prior
    code, err = run_rl_stage(monkeypatch, skill_model, capsys)
    assert code == 2 and f"{skill_model}: not a usable skill model" in err
    assert "format version 1 is not supported" in err and "`dvc repro skills@" in err


def test_a_missing_skill_model_names_the_command_that_makes_it(tmp_path, monkeypatch, capsys):
    missing = tmp_path / "models" / "skills" / "block" / "skill_model.pt"
    code, err = run_rl_stage(monkeypatch, missing, capsys)
    assert code == 2 and str(missing) in err and "`dvc repro skills@block`" in err


def test_the_checksum_catches_a_change_to_any_weight(skill_model):
    from pipeline.skills.model import SkillModel

    blob = torch.load(skill_model, weights_only=True)
    name = next(k for k in sorted(blob["state_dict"]) if blob["state_dict"][k].is_floating_point())
    blob["state_dict"][name] = blob["state_dict"][name].clone()
    blob["state_dict"][name].view(-1)[0] += 1e-6
    with pytest.raises(ValueError, match="do not match the checksum"):
        SkillModel.from_file_dict(blob)
    older = {k: v for k, v in torch.load(skill_model, weights_only=True).items()
             if k != "state_sha256"}
    assert SkillModel.from_file_dict(older)  # files written before the checksum still load


# -- services named by the environment ------------------------------------------------------------


def free_port() -> int:
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_a_ray_address_with_no_cluster_stops_the_stage_before_any_work(tmp_path, monkeypatch,
                                                                        capsys):
    import ray

    from stages.collect import main

    address = f"127.0.0.1:{free_port()}"
    monkeypatch.setenv("RAY_ADDRESS", address)
    with pytest.raises(SystemExit) as exited:
        main(["--dataset", "block", "--no-progress", "--out", str(tmp_path / "data"),
              "--metrics", str(tmp_path / "metrics.json")])
    assert exited.value.code == 2 and not ray.is_initialized()
    err = capsys.readouterr().err
    assert f"RAY_ADDRESS={address!r}: no Ray cluster answers there" in err
    assert not (tmp_path / "data").exists()


def test_an_mlflow_server_that_is_down_stops_the_stage_before_training(tmp_path, monkeypatch,
                                                                       capsys):
    from stages.skills import main

    uri = f"http://127.0.0.1:{free_port()}"
    monkeypatch.setenv("MLFLOW_TRACKING_URI", uri)
    with pytest.raises(SystemExit) as exited:
        main(["--dataset", "block", "--no-progress", "--out", str(tmp_path / "model")])
    assert exited.value.code == 2
    assert f"MLFLOW_TRACKING_URI={uri!r}: no MLflow server answers there" in capsys.readouterr().err
    assert not (tmp_path / "model").exists()


def test_a_server_that_answers_passes_the_check_whatever_its_status(monkeypatch):
    import threading
    from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer

    from pipeline.runtime import check_services

    class NotFound(BaseHTTPRequestHandler):
        def do_GET(self):
            self.send_error(404)

        def log_message(self, *args):
            pass

    server = ThreadingHTTPServer(("127.0.0.1", 0), NotFound)
    thread = threading.Thread(target=server.serve_forever, daemon=True)
    thread.start()
    try:
        host, port = server.server_address
        monkeypatch.setenv("MLFLOW_TRACKING_URI", f"http://{host}:{port}")
        monkeypatch.setenv("RAY_ADDRESS", f"{host}:{port}")  # something listens: not refused
        check_services()
    finally:
        server.shutdown()


# -- files that carry code -------------------------------------------------------------------------


class _TouchOnLoad:
    """Unpickling this runs ``Path.touch(marker)``: what a malicious model file would do."""

    def __init__(self, marker: Path):
        self.marker = marker

    def __reduce__(self):
        return Path.touch, (self.marker,)


def test_a_skill_model_that_carries_code_is_refused_without_running_it(skill_model, tmp_path,
                                                                       monkeypatch, capsys):
    marker = tmp_path / "code-ran"
    blob = torch.load(skill_model, weights_only=True)
    torch.save(dict(blob, training=_TouchOnLoad(marker)), skill_model)
    code, err = run_rl_stage(monkeypatch, skill_model, capsys)
    assert code == 2 and f"{skill_model}: not a usable skill model" in err
    assert not marker.exists(), "loading the skill model ran the code it carried"
    torch.load(skill_model, weights_only=False)  # the payload is real: a full unpickle runs it
    assert marker.exists()


def test_a_bc_policy_that_carries_code_is_refused_without_running_it(tmp_path):
    from pipeline.bc.train import load_policy

    marker, path = tmp_path / "code-ran", tmp_path / "policy.pt"
    torch.save({"format": "x", "payload": _TouchOnLoad(marker)}, path)
    with pytest.raises(ValueError, match=f"{path}: not a readable BC policy file"):
        load_policy(path)
    assert not marker.exists()


# -- a data set whose shards do not match its manifest ------------------------------------------


@pytest.mark.parametrize("fault", ["changed", "missing"])
def test_a_shard_that_does_not_match_the_manifest_stops_the_skills_stage(tmp_path, fault):
    import subprocess
    import sys

    from pipeline.skills import synthetic

    data = synthetic.write_dataset(tmp_path / "block", episodes=40, seed=1)
    shard = sorted(data.glob("shard-*.parquet"))[0]
    if fault == "changed":  # another valid Parquet file in its place
        other = synthetic.write_dataset(tmp_path / "other", episodes=40, seed=2)
        shard.write_bytes(sorted(other.glob("shard-*.parquet"))[0].read_bytes())
    else:
        shard.unlink()
    result = subprocess.run(
        [sys.executable, "-m", "stages.skills", "--dataset", "block", "--data", str(data),
         "--out", str(tmp_path / "out"), "--no-mlflow", "--no-progress"],
        capture_output=True, text=True, timeout=300)
    assert result.returncode == 2, result.stderr[-2000:]
    expected = "does not match its checksum" if fault == "changed" else "listed in the manifest"
    assert str(shard) in result.stderr and expected in result.stderr
    assert "dvc repro -f collect@block" in result.stderr
    assert not (tmp_path / "out").exists()


def test_the_exploration_stage_names_a_missing_skill_model(tmp_path, monkeypatch, capsys):
    import pipeline.exploration.tables
    from stages.exploration import main

    # a checkout without models, as the exploration stage sees it
    monkeypatch.setattr(pipeline.exploration.tables, "REPO_ROOT", tmp_path)
    code = main([])
    err = capsys.readouterr().err
    missing = tmp_path / "models" / "skills" / "block" / "skill_model.pt"
    assert code == 2 and str(missing) in err and "`dvc repro skills@block`" in err
