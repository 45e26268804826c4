"""Which Perlin noise setting gives the most diverse skills without breaking the controllers?

For each noise setting, runs the same seeded block-collection episodes (same scenes, same
controller draws; only the noise differs) in one process and measures, over the kept
trajectories:

- success rate per controller (the data must still show the skills working);
- skill diversity, the quantity the noise is there for: the controllers are deterministic, so
  without noise a state has exactly one skill; with noise the same state is followed by
  different H-step skills. Measured as the *path spread*: the RMS over all H-step windows (and
  x, y, z) of the summed deviation sum_t (executed_t - controller_t), i.e. how far (in action
  units x steps; one unit-step moves the gripper ~2.5 cm) a skill's path is pushed off the
  controller's within one window. White noise averages out over a window; correlated noise
  does not;
- the total variance of the flattened xyz windows (3H values) and its effective rank (exp of
  the entropy of the normalised PCA spectrum: in how many directions the windows spread);
- noise RMS per step (executed - controller action, xyz).

Rule used to pick the default (docs/decisions.md#perlin-noise): the largest path spread among the
settings whose success rate stays >= 90% of the noise-free rate for every controller.

    .venv/bin/python benchmarks/noise_diversity.py [--episodes 200] [--out benchmarks/results/noise_diversity.json]
"""

from __future__ import annotations

import argparse
import json
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

from pipeline.collect import collect_local
from pipeline.paths import REPO_ROOT
from pipeline.config import NoiseParams, load_params
from pipeline.noise import REFERENCE_NOISE

SETTINGS: dict[str, NoiseParams] = {
    "none": NoiseParams(amplitude=0.0),
    "reference (3 oct, period 1000, x0.5)": REFERENCE_NOISE,
    **{
        f"amp {a:.1f}, period {p:g}": NoiseParams(octaves=2, period=float(p), amplitude=a)
        for a in (0.1, 0.2, 0.3, 0.4)
        for p in (10, 20, 40)
    },
}


def measure(args: tuple[str, NoiseParams, int, str]) -> dict:
    label, noise, episodes, dataset = args
    params = load_params(REPO_ROOT / "params.yaml", scale="default")
    params = params.model_copy(update={"noise": noise})
    horizon = params.collect.horizon
    started = time.perf_counter()
    chunk = collect_local(params, dataset, 0, episodes)
    seconds = time.perf_counter() - started
    windows, drifts, noise_sq, n_rows = [], [], 0.0, 0
    for actions, raw in zip(chunk.actions, chunk.controller_actions):
        xyz = actions[:, :3].astype(np.float64)
        dev = xyz - raw[:, :3]
        noise_sq += float((dev**2).sum())
        n_rows += len(xyz)
        csum = np.vstack([np.zeros((1, 3)), np.cumsum(dev, axis=0)])
        drifts.append(csum[horizon:] - csum[:-horizon])
        for t in range(len(xyz) - horizon + 1):
            windows.append(xyz[t : t + horizon].reshape(-1))
    w = np.asarray(windows)
    path_spread = float(np.sqrt(np.mean(np.concatenate(drifts) ** 2)))
    eig = np.clip(np.linalg.eigvalsh(np.cov(w, rowvar=False)), 0, None)
    p = eig / eig.sum()
    effective_rank = float(np.exp(-(p[p > 0] * np.log(p[p > 0])).sum()))
    by_controller: dict[str, list[bool]] = {}
    for s in chunk.summaries:
        by_controller.setdefault(s["controller"], []).append(s["success"])
    return {
        "setting": label,
        "noise": noise.model_dump(mode="json"),
        "success_rate": {k: float(np.mean(v)) for k, v in sorted(by_controller.items())},
        "path_spread": path_spread,
        "window_variance": float(eig.sum()),
        "effective_rank": effective_rank,
        "noise_rms": float(np.sqrt(noise_sq / (3 * n_rows))),
        "kept": sum(s["kept"] for s in chunk.summaries),
        "mean_length": float(np.mean([s["length"] for s in chunk.summaries])),
        "seconds": seconds,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--episodes", type=int, default=200)
    parser.add_argument("--dataset", default="block")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--out", default=str(REPO_ROOT / "benchmarks/results/noise_diversity.json"))
    args = parser.parse_args()
    jobs = [(label, noise, args.episodes, args.dataset) for label, noise in SETTINGS.items()]
    with ProcessPoolExecutor(args.workers) as pool:
        rows = list(pool.map(measure, jobs))
    base = rows[0]["success_rate"]
    ok = [
        r for r in rows
        if all(r["success_rate"].get(k, 0.0) >= 0.9 * v for k, v in base.items())
    ]
    chosen = max(ok, key=lambda r: r["path_spread"])
    names = " / ".join(base)
    print(f"{'setting':38s} {'success ' + names:>30s} {'spread':>7s} {'win var':>8s} "
          f"{'eff rank':>8s} {'noise rms':>9s}")
    for r in rows:
        sr = " ".join(f"{v:.2f}" for v in r["success_rate"].values())
        mark = " <- chosen" if r is chosen else ("" if r in ok else "  (success < 90%)")
        print(f"{r['setting']:38s} {sr:>30s} {r['path_spread']:7.3f} {r['window_variance']:8.3f} "
              f"{r['effective_rank']:8.2f} {r['noise_rms']:9.3f}{mark}")
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps({"episodes": args.episodes, "dataset": args.dataset,
                               "chosen": chosen["setting"], "rows": rows}, indent=2) + "\n")
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
