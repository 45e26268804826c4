"""How far the residual moves what a skill does: the non-stationarity the paper warns about.

A high level that replays its decisions (``reskill_sac``) learns from transitions (s, g, summed
reward, s') collected while the residual acted as it did then; once the gate opens, the residual
changes what the same (s, g) leads to, so old transitions describe skills that no longer exist.
This module measures that change directly, at every evaluation of a method with a residual:
from each of a few seeded start states, the high level's deterministic first skill is run twice
in the real task, once with the decoder alone (w = 0) and once as the agent runs it now (the
residual's deterministic correction at the current gate w), and the end positions of the
gripper and of the task objects are compared. Before the gate opens the two runs are the same
skill (drift 0); the drift's growth over training is how far the skills replayed from early on
have moved from the ones now executed (docs/decisions.md#reskill-sac-buffer).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from pipeline.rl.envs.hierarchy import HIGH, RESIDUAL
from pipeline.rl.envs.task_env import task_step_counters
from pipeline.rl.evaluation.evaluate import training_rng_untouched


def first_skill_end(method, env, modules: dict, seed: int) -> np.ndarray:
    """The task's raw observation after the first skill of a seeded episode, every action the
    modules' deterministic one."""

    (counter,) = task_step_counters(env)
    obs, _ = env.reset(seed=seed)
    obs, _, terminated, truncated, _ = env.step(
        {HIGH: method.act(modules[HIGH], obs[HIGH], False)})
    while RESIDUAL in obs and HIGH not in obs and not (terminated["__all__"]
                                                       or truncated["__all__"]):
        action = method.act(modules[RESIDUAL], obs[RESIDUAL], False)
        obs, _, terminated, truncated, _ = env.step({RESIDUAL: action})
    return np.asarray(counter.observation, dtype=np.float64)


@training_rng_untouched
def skill_drift(method, env_config: dict[str, Any], modules: dict, seeds: list[int],
                gate: float, gripper: slice, objects: list[slice]) -> dict[str, float]:
    """Mean over ``seeds`` of the distance (m) between the first skill's end positions with the
    residual at ``gate`` and with the decoder alone: the gripper's (``gripper_m``) and the
    farthest-moved object's (``object_m``), with the gate it was measured at."""
    decoder_only = method.make_env(dict(env_config, residual_weight=0.0))
    as_trained = method.make_env(dict(env_config, residual_weight=gate))
    gripper_m, object_m = [], []
    try:
        for seed in seeds:
            alone = first_skill_end(method, decoder_only, modules, seed)
            corrected = first_skill_end(method, as_trained, modules, seed)
            gripper_m.append(float(np.linalg.norm(corrected[gripper] - alone[gripper])))
            object_m.append(max(float(np.linalg.norm(corrected[sl] - alone[sl]))
                                for sl in objects))
    finally:
        decoder_only.close()
        as_trained.close()
    return {"gate": float(gate), "gripper_m": float(np.mean(gripper_m)),
            "object_m": float(np.mean(object_m)), "states": len(seeds)}
