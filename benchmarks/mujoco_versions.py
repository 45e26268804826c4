"""Fetch env steps/s on the MuJoCo we pin (4.x, with our joint-look-up fix) against mujoco 3.11.0.

gymnasium-robotics 1.4.2 breaks on mujoco >= 3.12 (STACK.md). The two ways out are pinning
3.11.0 or keeping 4.x with ``pipeline.envs.mujoco_compat``; this measures which is faster.
mujoco 3.11.0 is installed once into the system temp dir (``pip install --target``) and put first
on ``PYTHONPATH`` of a child process, so both versions run from the same venv, interleaved in
rounds so that machine noise hits both alike. Prints a table and writes
``benchmarks/results/mujoco_versions.json``.

    .venv/bin/python benchmarks/mujoco_versions.py [--rounds 3] [--steps 2000]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

OLD_MUJOCO = "3.11.0"
RESULTS = Path(__file__).resolve().parent / "results" / "mujoco_versions.json"


def measure(steps: int, seed: int) -> dict:
    """In this process: env steps/s of FetchPickAndPlace-v4 under random actions."""
    import mujoco
    import numpy as np
    from gymnasium_robotics.envs.fetch.pick_and_place import MujocoFetchPickAndPlaceEnv

    env_cls = MujocoFetchPickAndPlaceEnv
    if tuple(int(p) for p in mujoco.__version__.split(".")[:2]) >= (3, 12):
        from pipeline.envs.mujoco_compat import with_fixed_joint_utils

        env_cls = with_fixed_joint_utils(env_cls)
    env = env_cls()
    rng = np.random.default_rng(seed)
    actions = rng.uniform(-1, 1, size=(steps, 4)).astype(np.float32)
    env.reset(seed=seed)
    start = time.perf_counter()
    for i, action in enumerate(actions):
        env.step(action)
        if (i + 1) % 50 == 0:
            env.reset()
    elapsed = time.perf_counter() - start
    return {"mujoco": mujoco.__version__, "steps_per_s": steps / elapsed}


def old_mujoco_dir() -> Path:
    target = Path(tempfile.gettempdir()) / "reskill-bench" / f"mujoco-{OLD_MUJOCO}"
    if not (target / "mujoco" / "__init__.py").exists():
        subprocess.run(
            [sys.executable, "-m", "pip", "install", "-q", "--no-deps", "--target", str(target),
             f"mujoco=={OLD_MUJOCO}"],
            check=True,
        )
    return target


def run_child(steps: int, seed: int, pythonpath: Path | None) -> dict:
    env = dict(os.environ)
    if pythonpath is not None:
        env["PYTHONPATH"] = os.pathsep.join(filter(None, [str(pythonpath), env.get("PYTHONPATH")]))
    out = subprocess.run(
        [sys.executable, __file__, "--child", "--steps", str(steps), "--seed", str(seed)],
        check=True, capture_output=True, text=True, env=env,
    ).stdout
    return json.loads(out.strip().splitlines()[-1])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--steps", type=int, default=2000)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.child:
        print(json.dumps(measure(args.steps, args.seed)))
        return

    old_dir = old_mujoco_dir()
    runs: dict[str, list[float]] = {}
    for _ in range(args.rounds):
        for pythonpath in (None, old_dir):
            result = run_child(args.steps, args.seed, pythonpath)
            runs.setdefault(result["mujoco"], []).append(result["steps_per_s"])
    (new, new_runs), (old, old_runs) = sorted(runs.items(), key=lambda kv: kv[0], reverse=True)
    summary = {
        "env": "FetchPickAndPlace-v4",
        "steps_per_run": args.steps,
        "rounds": args.rounds,
        "steps_per_s": {v: statistics.median(r) for v, r in runs.items()},
        "all_runs": runs,
        "ratio_new_over_old": statistics.median(new_runs) / statistics.median(old_runs),
    }
    print(f"{'mujoco':>8} | median env steps/s | runs")
    for version, values in runs.items():
        print(f"{version:>8} | {statistics.median(values):18.0f} | "
              + ", ".join(f"{v:.0f}" for v in values))
    print(f"mujoco {new} / {old}: {summary['ratio_new_over_old']:.2f}x")
    RESULTS.parent.mkdir(exist_ok=True)
    RESULTS.write_text(json.dumps(summary, indent=2))


if __name__ == "__main__":
    main()
