"""The skill-drift measure (``pipeline.rl.evaluation.drift``): zero while the gate is shut, the residual's
push when it is open, on the real task with real (seeded) modules."""

from __future__ import annotations

import numpy as np
import torch

from pipeline.config import load_params
from pipeline.rl.envs.hierarchy import RESIDUAL
from pipeline.rl.trial import Trial
from tests.test_rl_methods import TASK, skills_blob, skills_file  # noqa: F401  (fixtures)


def drift(skills_blob, gate: float, push: float | None) -> dict:
    """``skill_drift`` of reskill's untrained modules on the task; with ``push`` the residual's
    mean is that constant in the first action dimension (gripper x) and 0 elsewhere."""
    from pipeline.rl.evaluation.drift import skill_drift
    from pipeline.exploration.tables import GRIPPER, untrained_modules
    from pipeline.rl.methods import get_method
    from pipeline.skills.exploration import object_slices

    params = load_params()
    method = get_method("reskill")
    modules = untrained_modules(method, Trial(params, TASK, 0, skills_blob))
    if push is not None:
        last = modules[RESIDUAL].pi[-1]
        with torch.no_grad():
            last.weight.zero_()
            last.bias.zero_()
            last.bias[0] = push
    env_id = params.rl.tasks[TASK].env
    config = method.env_config(Trial(params, TASK, 0, skills_blob))
    return skill_drift(method, config, modules, [5, 6, 7], gate,
                       object_slices(env_id, [GRIPPER])[0], object_slices(env_id, ["object_pos"]))


def test_no_drift_while_the_gate_is_shut(skills_blob):
    measured = drift(skills_blob, gate=0.0, push=1.0)
    assert measured == {"gate": 0.0, "gripper_m": 0.0, "object_m": 0.0, "states": 3}


def test_an_open_gate_drifts_the_skill_by_the_residuals_push(skills_blob):
    small, large = drift(skills_blob, 1.0, push=0.2), drift(skills_blob, 1.0, push=1.0)
    # the residual adds w * da to every decoded action of the skill (H steps): the gripper
    # ends elsewhere, the farther the larger the push
    assert 0.005 < small["gripper_m"] < large["gripper_m"]
    assert np.isfinite(large["object_m"]) and large["object_m"] >= 0.0
    half = drift(skills_blob, 0.5, push=1.0)
    assert 0.0 < half["gripper_m"] < large["gripper_m"]


def test_measuring_and_evaluating_leave_the_training_rng_where_it_was(skills_blob):
    # Building an eval env initialises the skill decoder's modules from torch's global
    # generator; without the fork a trial's training after an evaluation (and its drift
    # measurement) sampled different actions than the same trial without one.
    from pipeline.rl.evaluation.drift import skill_drift
    from pipeline.rl.evaluation.evaluate import evaluate
    from pipeline.exploration.tables import GRIPPER, untrained_modules
    from pipeline.rl.methods import get_method
    from pipeline.skills.exploration import object_slices

    params = load_params()
    method = get_method("reskill")
    modules = untrained_modules(method, Trial(params, TASK, 0, skills_blob))
    config = method.env_config(Trial(params, TASK, 0, skills_blob))
    env_id = params.rl.tasks[TASK].env
    torch.manual_seed(123)
    expected = torch.rand(3)
    torch.manual_seed(123)
    skill_drift(method, config, modules, [5], 0.5, object_slices(env_id, [GRIPPER])[0],
                object_slices(env_id, ["object_pos"]))
    evaluate(method, config, modules, episodes=1, seed=0, gate=0.5, stochastic=True)
    assert torch.equal(torch.rand(3), expected)
