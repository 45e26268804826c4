"""pipeline.config: the shipped parameter files validate; bad input is refused with its key named."""

from __future__ import annotations

import copy
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from param_files import with_value  # tests/param_files.py
from pipeline.paths import REPO_ROOT
from pipeline.config import SCALES, ParamsError, load_params, set_scale

BASE = yaml.safe_load((REPO_ROOT / "params.yaml").read_text())


def _mapping_paths(node, prefix=()):
    """Every path in the params tree that leads to a mapping (where a key could be misspelt)."""
    if isinstance(node, dict):
        yield prefix
        for key, value in node.items():
            yield from _mapping_paths(value, (*prefix, key))


def _leaf_paths(node, prefix=()):
    if isinstance(node, dict):
        for key, value in node.items():
            yield from _leaf_paths(value, (*prefix, key))
    else:
        yield prefix, node


def _write_params(tmp_path: Path, data: dict, overlays: dict[str, dict] | None = None) -> Path:
    (tmp_path / "params").mkdir(exist_ok=True)
    for scale in SCALES:
        shutil.copy(REPO_ROOT / "params" / f"{scale}.yaml", tmp_path / "params" / f"{scale}.yaml")
    for scale, overlay in (overlays or {}).items():
        (tmp_path / "params" / f"{scale}.yaml").write_text(yaml.safe_dump(overlay))
    path = tmp_path / "params.yaml"
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return path




@pytest.mark.parametrize("scale", SCALES)
def test_every_shipped_scale_validates(scale):
    params = load_params(REPO_ROOT / "params.yaml", scale=scale)
    assert params.scale == scale


def test_overlay_changes_only_what_it_names(tmp_path):
    path = _write_params(tmp_path, BASE, {"smoke": {"run": {"seed": 7}}})
    params = load_params(path, scale="smoke")
    assert params.run.seed == 7
    assert params.run.num_cpus == load_params(path, scale="default").run.num_cpus


@pytest.mark.parametrize("where", list(_mapping_paths(BASE)), ids=lambda p: ".".join(p) or "top")
def test_unknown_key_anywhere_is_named(tmp_path, where):
    bogus = "definitely_not_a_parameter"
    node = copy.deepcopy(BASE)
    target = node
    for key in where:
        target = target[key]
    target[bogus] = 1
    with pytest.raises(ParamsError, match=bogus):
        load_params(_write_params(tmp_path, node))


@pytest.mark.parametrize(
    "leaf", [p for p, v in _leaf_paths(BASE) if isinstance(v, (int, float)) and not isinstance(v, bool)],
    ids=lambda p: ".".join(p),
)
def test_numbers_reject_strings(tmp_path, leaf):
    with pytest.raises(ParamsError, match=r"\.".join(leaf)):
        load_params(_write_params(tmp_path, with_value(BASE, leaf, "three")))


def test_negative_seed_names_key_value_and_bound(tmp_path):
    with pytest.raises(ParamsError) as err:
        load_params(_write_params(tmp_path, with_value(BASE, ("run", "seed"), -1)))
    message = str(err.value)
    assert "run.seed" in message and "-1" in message and "greater than or equal to 0" in message


def test_names_that_refer_to_nothing_are_one_line_each(tmp_path):
    data = with_value(BASE, ("collect", "datasets", "block", "controllers"), {"nope": 1.0})
    data = with_value(data, ("rl", "methods"), ["bogus"])
    with pytest.raises(ParamsError) as err:
        load_params(_write_params(tmp_path, data))
    lines = str(err.value).splitlines()
    own_seeds = sorted(BASE["rl"]["method_seeds"])  # each names a method no longer in rl.methods
    assert f"{2 + len(own_seeds)} invalid parameter(s)" in lines[0]
    assert "controllers.nope" in lines[1] and "allowed: push" in lines[1]
    assert "rl.methods = 'bogus'" in lines[2] and "allowed: reskill" in lines[2]
    assert len(lines) == 3 + len(own_seeds)
    for method in own_seeds:
        assert any(f"rl.method_seeds.{method} = [0]: not in rl.methods (bogus)" in line
                   for line in lines[3:])


def test_efficiency_pairs_name_two_known_methods(tmp_path):
    unknown = with_value(BASE, ("report", "efficiency_pairs"), [["reskill_sac", "resk1ll"]])
    with pytest.raises(ParamsError, match=r"report.efficiency_pairs = \['reskill_sac', 'resk1ll'\]: "
                                          r"unknown method 'resk1ll'; allowed: reskill"):
        load_params(_write_params(tmp_path, unknown))
    itself = with_value(BASE, ("report", "efficiency_pairs"), [["reskill", "reskill"]])
    with pytest.raises(ParamsError, match="compares a method with itself"):
        load_params(_write_params(tmp_path, itself))
    three = with_value(BASE, ("report", "efficiency_pairs"), [["reskill", "ppo", "sac"]])
    with pytest.raises(ParamsError, match=r"report.efficiency_pairs"):
        load_params(_write_params(tmp_path, three))


def test_the_skills_action_target_needs_one_allowed_value_per_data_set(tmp_path):
    missing = with_value(BASE, ("skills", "action_target"), {"block": "controller"})
    with pytest.raises(ParamsError, match=r"skills.action_target = \{'block': 'controller'\}: "
                                          r"needs one entry per data set: block, hook"):
        load_params(_write_params(tmp_path, missing))
    wrong = with_value(BASE, ("skills", "action_target", "hook"), "noisy")
    with pytest.raises(ParamsError, match=r"skills.action_target.hook.*'controller' or 'executed'"):
        load_params(_write_params(tmp_path, wrong))
    params = load_params(_write_params(tmp_path, BASE))
    assert params.skills.action_target == BASE["skills"]["action_target"]


def test_overlay_may_not_invent_keys(tmp_path):
    path = _write_params(tmp_path, BASE, {"smoke": {"run": {"sede": 1}}})
    with pytest.raises(ParamsError, match=r"smoke\.yaml: unknown key 'run\.sede'"):
        load_params(path, scale="smoke")


def test_unknown_scale_lists_the_allowed_ones(tmp_path):
    with pytest.raises(ParamsError, match="default, smoke, paper"):
        load_params(_write_params(tmp_path, dict(BASE, scale="huge")))


def test_set_scale_keeps_comments_and_round_trips(tmp_path):
    path = _write_params(tmp_path, BASE)
    path.write_text("# a comment that must survive\n" + path.read_text())
    set_scale("smoke", path)
    assert path.read_text().startswith("# a comment that must survive\n")
    assert load_params(path).scale == "smoke"
    set_scale("default", path)
    assert load_params(path).scale == "default"


def test_cli_exits_2_and_names_the_key(tmp_path):
    path = _write_params(tmp_path, with_value(BASE, ("run", "seed"), -5))
    result = subprocess.run(
        [sys.executable, "-m", "pipeline.config", "check", "--params", str(path)],
        capture_output=True, text=True, timeout=60,
    )
    assert result.returncode == 2
    assert "run.seed = -5" in result.stderr


@pytest.mark.parametrize(
    "change, key",
    [
        (("run", "definitely_not_a_parameter"), "run.definitely_not_a_parameter"),
        (("collect", "datasets", "block", "episodes"), "collect.datasets.block.episodes"),
    ],
    ids=["unknown-key", "negative-count"],
)
def test_first_stage_refuses_bad_params_before_any_work(tmp_path, change, key):
    """The first stage of `dvc repro` exits with 2 at once, naming the key; nothing is written."""
    path = _write_params(tmp_path, with_value(BASE, change, -3))
    out = tmp_path / "out"
    result = subprocess.run(
        [sys.executable, "-m", "stages.collect", "--dataset", "block", "--params", str(path),
         "--out", str(out), "--metrics", str(tmp_path / "metrics.json"), "--no-progress"],
        capture_output=True, text=True, timeout=120, cwd=REPO_ROOT,
    )
    assert result.returncode == 2
    assert key in result.stderr
    assert not out.exists()


def test_code_defaults_are_the_default_scale():
    # every number has one home: a code default must equal params.yaml's value
    from pipeline.config import Params

    def differences(code, file, path=""):
        if isinstance(code, dict) and isinstance(file, dict):
            return [d for key in sorted(set(code) | set(file))
                    for d in differences(code.get(key), file.get(key), f"{path}.{key}")]
        return [] if code == file else [f"{path}: code {code!r}, params.yaml {file!r}"]

    assert differences(Params().model_dump(mode="json"),
                       load_params(scale="default").model_dump(mode="json")) == []
