"""benchmarks/plot_curves.py: trial_curve.py's JSON curves into one figure, bad files refused by name."""

from __future__ import annotations

import json

import matplotlib.image
import pytest

from benchmarks.plot_curves import load_curve, main


def _curve_file(path, rates, episodes=100):
    points = [{"env_steps": 24000.0 * (i + 1), "success_rate": rate,
               "stochastic_success_rate": rate / 2} for i, rate in enumerate(rates)]
    path.write_text(json.dumps({"args": {"episodes": episodes, "seed": 0}, "curve": points}))
    return path


def test_two_runs_and_a_reference_make_one_image(tmp_path):
    first = _curve_file(tmp_path / "a.json", [0.2, 0.5, 0.7])
    second = _curve_file(tmp_path / "b.json", [0.1, 0.3])
    out = main([f"default={first}", str(second), "--reference", "push controller=0.65",
                "--title", "slippery_push", "--out", str(tmp_path / "figs" / "curves.png")])
    image = matplotlib.image.imread(out)
    assert image.shape[0] > 100 and image.shape[1] > 100
    assert sorted(p.name for p in out.parent.iterdir()) == ["curves.png"]  # no temporary left


@pytest.mark.parametrize("content", ["not json", json.dumps({"curve": []}),
                                     json.dumps({"curve": [{"env_steps": 1}]})])
def test_a_file_without_a_curve_is_refused_by_name(tmp_path, content):
    path = tmp_path / "bad.json"
    path.write_text(content)
    with pytest.raises(SystemExit, match="bad.json"):
        load_curve(path)


def test_a_reference_that_is_not_a_rate_is_refused(tmp_path):
    run = _curve_file(tmp_path / "a.json", [0.2])
    with pytest.raises(SystemExit, match="'high' is not a success rate"):
        main([str(run), "--reference", "controller=high", "--out", str(tmp_path / "c.png")])
