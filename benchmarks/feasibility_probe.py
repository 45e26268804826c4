"""What do the skills reach on each task before any learning?

Per task, seeded episodes in which a new skill is picked every H steps and executed as decoded
(no residual, no learning), with z from the skill prior:

- ``prior``: g ~ N(0, I), z = f^-1(g, s): what ReSkill's high level explores with at the start;
- ``prior_mode``: g = 0, the prior's most likely skill in every state: what a deterministic
  high level whose mean starts at 0 executes;
- ``search``: at every decision, ``--candidates`` skills drawn from the prior are each run for
  H steps from a copy of the simulator's state, and the one that ends in success (else nearest
  the goal, the object's xy distance) is executed: a greedy planner with the true simulator,
  no residual. It bounds what a high level without residual can get out of these skills (a
  one-skill lookahead, so not a strict upper bound): far above ``prior`` and a trained
  ``reskill_no_residual``, the RL is what falls short; near them, the skills are;
- ``replay``: the task's matching scripted controller (or ``--replay-controller``) runs an
  episode (no noise); each of its
  H-step windows is encoded (posterior mean) and the same episode (same reset seed) is run again
  with those skills decoded closed-loop. It measures how faithfully the skill model reproduces
  the controller it was trained on (on the collection env) or the controller's behaviour on a
  new task: a low value caps what a high level without residual can reach.

Reported per task and strategy: success at the last step (the evaluation's criterion), the
share of episodes that are at the goal at some step, and the object's highest lift above its
start (median and the share of episodes lifting it more than 5 cm). Success rates come with a
95% Wilson interval. It tells which tasks the skills alone can reach and what the residual must
add (e.g. lift over a rim).

    .venv/bin/python benchmarks/feasibility_probe.py [--episodes 200] [--tasks slippery_push ...] \
        [--strategies prior search ...] [--candidates 32]

Reads the trained skill models (``models/skills/<data set>/skill_model.pt``, from
``dvc repro skills@block skills@hook``); writes ``benchmarks/results/feasibility.json``.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from pipeline.paths import REPO_ROOT
from pipeline.config import load_params
from pipeline.controllers.evaluate import wilson_interval
from pipeline.rl.envs.skill_policy import FrozenSkills

STRATEGIES = ("prior", "prior_mode", "search", "replay")
PROBE_TASKS = {"block_collect": ("ReSkill/BlockCollect-v0", "block")}
"""The ladder's task (the skills' own collection env) next to the downstream ``rl.tasks``."""
LIFT = 0.05


def controller_skills(env, skills: FrozenSkills, controller: str, seed: int) -> list[np.ndarray]:
    """Posterior means of the H-step windows of one noise-free controller episode."""
    import torch

    from pipeline.controllers import make_controller

    policy = make_controller(controller)
    policy.reset()
    obs, _ = env.reset(seed=seed)
    observations, actions, done = [], [], False
    while not done:
        action = np.clip(policy(obs), -1.0, 1.0)
        observations.append(obs.astype(np.float32))
        actions.append(action.astype(np.float32))
        obs, _, terminated, truncated, _ = env.step(action)
        done = terminated or truncated
    H = skills.horizon
    obs_windows = np.stack([observations[k:k + H] for k in range(0, len(actions) - H + 1, H)])
    act_windows = np.stack([actions[k:k + H] for k in range(0, len(actions) - H + 1, H)])
    with torch.no_grad():
        mean, _ = skills.model.encode(torch.as_tensor(obs_windows), torch.as_tensor(act_windows))
    return list(mean.numpy())


def search_skill(env, skills: FrozenSkills, obs: np.ndarray, rng, candidates: int) -> np.ndarray:
    """The best of ``candidates`` prior skills from this state, each tried for H steps on the
    task's own simulator (its whole ``MjData`` saved and restored: Fetch's mocap action reads
    positions the last step computed; the time limit's count is not touched)."""
    import mujoco

    task = env.unwrapped
    model, data = task.model, task.data
    saved = mujoco.MjData(model)
    mujoco.mj_copyData(saved, model, data)
    best, best_score = None, None
    for _ in range(candidates):
        z = skills.prior_inverse(rng.standard_normal(skills.latent_dim).astype(np.float32), obs)
        state, success = obs, False
        for _ in range(skills.horizon):
            state, _, _, _, info = task.step(skills.decode(state, z))
            success = bool(info["is_success"])
        score = (success, -task._object_xy_distance())
        if best_score is None or score > best_score:
            best, best_score = z, score
        mujoco.mj_copyData(data, model, saved)
    return best


def probe(env_id: str, skills: FrozenSkills, strategy: str, episodes: int, seed: int,
          envs_params, replay_controller: str | None = None, candidates: int = 32) -> dict:
    import pipeline.envs as envs
    from pipeline.controllers import BASELINE_FOR

    object_z = envs.layout(env_id)["object_pos"].start + 2
    env = envs.make_env(env_id, envs_params)
    rng = np.random.default_rng(seed)
    final, reached, lifts = [], [], []
    for episode in range(episodes):
        if strategy == "replay":
            replayed = controller_skills(env, skills, replay_controller or BASELINE_FOR[env_id],
                                         seed + episode)
        obs, _ = env.reset(seed=seed + episode)
        start_z, top, ever, success, done, t = obs[object_z], obs[object_z], False, False, False, 0
        while not done:
            if strategy == "replay":
                z = replayed[min(t // skills.horizon, len(replayed) - 1)]
            elif strategy == "search" and t % skills.horizon == 0:
                z = search_skill(env, skills, obs, rng, candidates)
            elif t % skills.horizon == 0:
                g = (rng.standard_normal(skills.latent_dim) if strategy == "prior"
                     else np.zeros(skills.latent_dim))
                z = skills.prior_inverse(g.astype(np.float32), obs)
            obs, _, terminated, truncated, info = env.step(skills.decode(obs, z))
            success = bool(info["is_success"])
            ever |= success
            top = max(top, obs[object_z])
            done, t = terminated or truncated, t + 1
        final.append(success)
        reached.append(ever)
        lifts.append(top - start_z)
    env.close()
    n, k = len(final), int(np.sum(final))
    return {
        "episodes": n,
        "success_rate": k / n,
        "success_ci95": wilson_interval(k, n),
        "ever_at_goal": float(np.mean(reached)),
        "lift_median_m": float(np.median(lifts)),
        "lift_max_m": float(np.max(lifts)),
        f"share_lifted_over_{int(LIFT * 100)}cm": float(np.mean(np.array(lifts) > LIFT)),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=200)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--tasks", nargs="*", default=None,
                        help="task names (rl.tasks, plus block_collect); default: all")
    parser.add_argument("--model", action="append", default=[], metavar="DATASET=PATH",
                        help="use this skill model file for a data set (e.g. a variant)")
    parser.add_argument("--strategies", nargs="*", default=list(STRATEGIES), choices=STRATEGIES)
    parser.add_argument("--replay-controller", default=None, metavar="NAME",
                        help="controller whose skills `replay` encodes (default: the task's "
                        "matching one, pipeline.controllers.BASELINE_FOR)")
    parser.add_argument("--candidates", type=int, default=32,
                        help="prior skills tried per decision by `search`")
    parser.add_argument("--out", type=Path, default=REPO_ROOT / "benchmarks" / "results" /
                        "feasibility.json")
    args = parser.parse_args()

    params = load_params()
    tasks = {**PROBE_TASKS, **{name: (t.env, t.skills) for name, t in params.rl.tasks.items()}}
    chosen = args.tasks or list(tasks)
    unknown = [t for t in chosen if t not in tasks]
    if unknown:
        parser.error(f"--tasks: unknown {unknown}; allowed: {', '.join(tasks)}")
    models = {dataset: REPO_ROOT / "models" / "skills" / dataset / "skill_model.pt"
              for dataset in params.collect.datasets}
    for item in args.model:
        dataset, _, path = item.partition("=")
        if dataset not in models or not path:
            parser.error(f"--model {item!r}: expected DATASET=PATH with DATASET in {list(models)}")
        models[dataset] = Path(path)
    results = {}
    print(f"| task | strategy | success (95% CI) | ever at goal | median lift | "
          f"lift > {int(LIFT * 100)} cm | episodes |")
    print("| --- | --- | --- | --- | --- | --- | --- |")
    for task in chosen:
        env_id, dataset = tasks[task]
        model = models[dataset]
        if not model.exists():
            raise SystemExit(f"no skill model at {model}; run `dvc repro skills@{dataset}`")
        skills = FrozenSkills.from_file(model)
        for strategy in args.strategies:
            started = time.perf_counter()
            r = probe(env_id, skills, strategy, args.episodes, args.seed, params.envs,
                      args.replay_controller, args.candidates)
            r["seconds"] = time.perf_counter() - started
            results.setdefault(task, {})[strategy] = r
            low, high = r["success_ci95"]
            print(f"| {task} | {strategy} | {r['success_rate']:.3f} ({low:.3f}-{high:.3f}) | "
                  f"{r['ever_at_goal']:.3f} | {100 * r['lift_median_m']:.1f} cm | "
                  f"{r[f'share_lifted_over_{int(LIFT * 100)}cm']:.3f} | {r['episodes']} |",
                  flush=True)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(results, indent=2))


if __name__ == "__main__":
    main()
