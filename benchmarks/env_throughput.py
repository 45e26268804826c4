"""Env steps/s of the six ReSkill envs and of gymnasium-robotics' FetchPickAndPlace-v4, each
against its own physics ceiling (bare ``mj_step`` over the same substeps, on the same model,
from the same states).

All seven are built through ``gymnasium.make`` (so all carry the same TimeLimit, OrderEnforcing
and PassiveEnvChecker wrappers) and driven by the same seeded random actions, with a reset at
every time limit. FetchPickAndPlace-v4 runs with ``pipeline.envs.mujoco_compat``'s joint fix
(it asserts on MuJoCo 4 otherwise). Measurements are interleaved in rounds (env, its ceiling,
next env, ...) and timed in process CPU time, so that other processes' load hits all alike;
medians over rounds are reported.

Checks (exit status 1 if either fails):
- BlockCollect (same robot, one block) is at least as fast as FetchPickAndPlace-v4;
- every env reaches at least the share of its ceiling that FetchPickAndPlace-v4 reaches.

    .venv/bin/python benchmarks/env_throughput.py [--rounds 3] [--steps 1500]

Prints a table and writes ``benchmarks/results/env_throughput.json``.
"""

from __future__ import annotations

import argparse
import json
import platform
import statistics
import sys
import time
from pathlib import Path

import gymnasium as gym
import mujoco
import numpy as np

import pipeline.envs as E
from pipeline.envs.mujoco_compat import with_fixed_joint_utils

# CPU time of this process, not wall time: the machine is shared, and other processes' load
# would otherwise land in one measurement and not in the next. (One thread: MuJoCo steps
# single-threaded here.)
_clock = time.process_time
RESULTS = Path(__file__).resolve().parent / "results" / "env_throughput.json"
FETCH_ID = "Bench/FetchPickAndPlaceFixed-v4"
BASELINE = "FetchPickAndPlace-v4"


def _register_fetch() -> None:
    from gymnasium_robotics.envs.fetch.pick_and_place import MujocoFetchPickAndPlaceEnv

    if FETCH_ID not in gym.registry:
        gym.register(FETCH_ID, entry_point=with_fixed_joint_utils(MujocoFetchPickAndPlaceEnv),
                     max_episode_steps=50)


def env_steps_per_s(env: gym.Env, actions: np.ndarray, seed: int) -> float:
    env.reset(seed=seed)
    start = _clock()
    for action in actions:
        _, _, terminated, truncated, _ = env.step(action)
        if terminated or truncated:
            env.reset()
    return len(actions) / (_clock() - start)


def ceiling_steps_per_s(env: gym.Env, actions: np.ndarray, seed: int) -> float:
    """Env steps/s if a step were nothing but its physics (mj_step x n_substeps), along the
    same trajectory: the rollout is replayed, its physics state saved after every step, and
    only mj_step from each saved state is timed."""
    u = env.unwrapped
    kind = mujoco.mjtState.mjSTATE_INTEGRATION
    saved = []
    env.reset(seed=seed)
    for action in actions:
        _, _, terminated, truncated, _ = env.step(action)
        state = np.empty(mujoco.mj_stateSize(u.model, kind))
        mujoco.mj_getState(u.model, u.data, state, kind)
        saved.append((u.model, state))
        if terminated or truncated:
            env.reset()
    scratch: dict[int, mujoco.MjData] = {}
    physics = 0.0
    for model, state in saved:
        data = scratch.setdefault(id(model), mujoco.MjData(model))
        mujoco.mj_setState(model, data, state, kind)
        start = _clock()
        mujoco.mj_step(model, data, nstep=u.n_substeps)
        physics += _clock() - start
    return len(saved) / physics


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--steps", type=int, default=1500, help="env steps per env per round")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", default=str(RESULTS))
    args = parser.parse_args(argv)

    _register_fetch()
    names = (BASELINE, *E.ENV_IDS)
    envs = {BASELINE: gym.make(FETCH_ID), **{i: E.make_env(i) for i in E.ENV_IDS}}
    actions = np.random.default_rng(args.seed).uniform(-1, 1, (args.steps, 4)).astype(np.float32)
    env_rates = {n: [] for n in names}
    ceilings = {n: [] for n in names}
    for _ in range(args.rounds):
        for name in names:
            env_rates[name].append(env_steps_per_s(envs[name], actions, args.seed))
            ceilings[name].append(ceiling_steps_per_s(envs[name], actions, args.seed))

    rows = {}
    for name in names:
        rate, ceiling = statistics.median(env_rates[name]), statistics.median(ceilings[name])
        rows[name] = {
            "env_steps_per_s": round(rate, 1),
            "physics_ceiling_steps_per_s": round(ceiling, 1),
            "share_of_ceiling": round(rate / ceiling, 3),
            "n_substeps": envs[name].unwrapped.n_substeps,
            "env_steps_per_s_rounds": [round(r, 1) for r in env_rates[name]],
        }
    base = rows[BASELINE]
    checks = {
        "block_collect_at_least_as_fast_as_fetch": rows["ReSkill/BlockCollect-v0"]["env_steps_per_s"]
        >= base["env_steps_per_s"],
        "every_share_at_least_fetchs": all(
            r["share_of_ceiling"] >= base["share_of_ceiling"] for r in rows.values()
        ),
    }
    result = {
        "rows": rows,
        "checks": checks,
        "rounds": args.rounds,
        "steps_per_round": args.steps,
        "mujoco": mujoco.__version__,
        "python": platform.python_version(),
        "machine": platform.machine(),
    }
    print(f"{'env':28s} {'steps/s':>9s} {'ceiling':>9s} {'share':>6s} {'vs Fetch':>8s}")
    for name, r in rows.items():
        print(
            f"{name:28s} {r['env_steps_per_s']:9.1f} {r['physics_ceiling_steps_per_s']:9.1f} "
            f"{r['share_of_ceiling']:6.3f} {r['env_steps_per_s'] / base['env_steps_per_s']:8.2f}"
        )
    for check, ok in checks.items():
        print(f"{'PASS' if ok else 'FAIL'}  {check}")
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(result, indent=2) + "\n")
    return 0 if all(checks.values()) else 1


if __name__ == "__main__":
    sys.exit(main())
