"""Collection throughput (env steps/s) on the block data set: plain loop vs 1 vs N Ray actors.

All in one run, on the same episodes (indices 0 .. episodes-1, so the same env steps):

- ``plain``: ``collect_local`` in this process, no Ray, no shards written;
- ``N plain processes``: the same episodes split over N plain processes (no Ray), the ceiling
  of what N cores give this workload *during this run* (on a shared or SMT machine it is well
  under N x): it tells whether a poor actor speed-up is Ray's fault or the machine's;
- ``1 actor`` and ``N actors``: the full stage ``collect_dataset`` (actors, shards, manifest)
  into a fresh temporary folder. Two figures: *end to end*, from the call to its return with Ray
  already started (actor start-up and shard writing included; the cluster's own ~5 s start is
  not), and *steady*, from the moment every actor has built its env to the last shard.

The runs are interleaved ``--repeats`` times (the order rotating) and the best of each is
reported: the machine is shared, and the best run is the one least disturbed by others.

Prints a table and writes JSON (default ``benchmarks/results/collect_throughput.json``) with
the speed-ups and the estimated time to collect the paper's 40k block trajectories with N
actors on this machine.

    .venv/bin/python benchmarks/collect_throughput.py [--episodes 1600] [--actors 2] [--repeats 2]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

from pipeline.collect import collect_dataset, collect_local
from pipeline.runtime import init_ray
from pipeline.paths import REPO_ROOT
from pipeline.config import Params, load_params
from pipeline.runtime import shutdown_ray

PAPER_TRAJECTORIES = 40_000


def with_collect(params: Params, dataset: str, episodes: int, **collect) -> Params:
    d = params.model_dump(mode="json")
    d["collect"]["datasets"][dataset]["episodes"] = episodes
    d["collect"].update(collect)
    return Params.model_validate(d)


def run_plain(params: Params, dataset: str, episodes: int) -> dict:
    started = time.perf_counter()
    chunk = collect_local(params, dataset, 0, episodes)
    seconds = time.perf_counter() - started
    steps = sum(s["length"] for s in chunk.summaries)
    kept = sum(s["kept"] for s in chunk.summaries)
    return {"seconds": seconds, "steady_seconds": seconds, "env_steps": steps,
            "trajectories": kept}


def _plain_part(args: tuple[dict, str, int, int]) -> dict:
    params, dataset, start, stop = args
    chunk = collect_local(Params.model_validate(params), dataset, start, stop)
    return {"env_steps": sum(s["length"] for s in chunk.summaries),
            "trajectories": sum(s["kept"] for s in chunk.summaries)}


def run_plain_processes(pool, params: Params, dataset: str, episodes: int, n: int) -> dict:
    bounds = np.linspace(0, episodes, n + 1).astype(int)
    jobs = [(params.model_dump(mode="json"), dataset, int(a), int(b))
            for a, b in zip(bounds[:-1], bounds[1:])]
    started = time.perf_counter()
    parts = list(pool.map(_plain_part, jobs))
    seconds = time.perf_counter() - started
    return {"seconds": seconds, "steady_seconds": seconds,
            "env_steps": sum(p["env_steps"] for p in parts),
            "trajectories": sum(p["trajectories"] for p in parts)}


def run_stage(params: Params, dataset: str, episodes: int, actors: int) -> dict:
    p = with_collect(params, dataset, episodes, num_actors=actors)
    with tempfile.TemporaryDirectory(prefix="collect-bench-") as tmp:
        started = time.perf_counter()
        result = collect_dataset(p, dataset, Path(tmp) / dataset, progress=False)
        seconds = time.perf_counter() - started
    return {"seconds": seconds, "steady_seconds": result["timing"]["collect_s"],
            "env_steps": result["env_steps"], "trajectories": result["trajectories"]}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--episodes", type=int, default=1600, help="episodes per measurement")
    parser.add_argument("--actors", type=int, default=os.cpu_count() or 2, help="N")
    parser.add_argument("--repeats", type=int, default=2)
    parser.add_argument("--dataset", default="block")
    parser.add_argument("--out", default=str(REPO_ROOT / "benchmarks/results/collect_throughput.json"))
    args = parser.parse_args()

    params = load_params(REPO_ROOT / "params.yaml", scale="default")
    params = with_collect(params, args.dataset, args.episodes, episodes_per_shard=200)
    init_ray(max(args.actors, 1))
    n_name = f"{args.actors} actors"
    ceiling = f"{args.actors} plain procs"
    all_runs: dict[str, list[dict]] = {"plain loop": [], ceiling: [], "1 actor": [], n_name: []}
    pool = ProcessPoolExecutor(args.actors)
    try:
        # warm the pool up (imports, env build) so that its runs time only the episodes
        list(pool.map(_plain_part, [(params.model_dump(mode="json"), args.dataset, 0, 1)] * args.actors))
        runners = {
            "plain loop": lambda: run_plain(params, args.dataset, args.episodes),
            ceiling: lambda: run_plain_processes(pool, params, args.dataset, args.episodes,
                                                 args.actors),
            "1 actor": lambda: run_stage(params, args.dataset, args.episodes, 1),
            n_name: lambda: run_stage(params, args.dataset, args.episodes, args.actors),
        }
        names = list(runners)
        for r in range(args.repeats):  # rotate the order: no run always goes first
            for name in names[r % len(names):] + names[: r % len(names)]:
                all_runs[name].append(runners[name]())
    finally:
        pool.shutdown()
        shutdown_ray()
    for rs in all_runs.values():
        for r in rs:
            r["steps_per_s"] = r["env_steps"] / r["seconds"]
            r["steady_steps_per_s"] = r["env_steps"] / r["steady_seconds"]
    runs = {name: max(rs, key=lambda r: r["steps_per_s"]) for name, rs in all_runs.items()}
    steady = {name: max(r["steady_steps_per_s"] for r in rs) for name, rs in all_runs.items()}
    one, many = runs["1 actor"], runs[n_name]
    speedup = many["steps_per_s"] / one["steps_per_s"]
    steady_speedup = steady[n_name] / steady["1 actor"]
    steps_per_traj = many["env_steps"] / many["trajectories"]
    eta_hours = PAPER_TRAJECTORIES * steps_per_traj / many["steps_per_s"] / 3600

    print(f"{args.dataset}: {args.episodes} episodes per run, {os.cpu_count()} CPUs, "
          f"best of {args.repeats}")
    print(f"{'run':15s} {'env steps':>10s} {'seconds':>8s} {'steps/s':>9s} {'vs 1 actor':>10s} "
          f"{'steady steps/s':>14s} {'vs 1 actor':>10s}")
    for name, r in runs.items():
        print(f"{name:15s} {r['env_steps']:10d} {r['seconds']:8.2f} {r['steps_per_s']:9.0f} "
              f"{r['steps_per_s'] / one['steps_per_s']:9.2f}x {steady[name]:14.0f} "
              f"{steady[name] / steady['1 actor']:9.2f}x")
    print(f"speed-up {n_name} / 1 actor: {speedup:.2f}x end to end, {steady_speedup:.2f}x steady")
    hw = runs[ceiling]["steps_per_s"] / runs["plain loop"]["steps_per_s"]
    print(f"machine ceiling during this run ({ceiling} / plain loop): {hw:.2f}x")
    print(f"40k {args.dataset} trajectories ({steps_per_traj:.1f} env steps each incl. dropped "
          f"episodes) with {n_name}: ~{eta_hours * 60:.0f} min")

    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps({
        "dataset": args.dataset,
        "episodes_per_run": args.episodes,
        "cpus": os.cpu_count(),
        "machine": platform.processor() or platform.machine(),
        "repeats": args.repeats,
        "best": runs,
        "all": all_runs,
        "steady_steps_per_s": steady,
        "speedup_n_vs_1": speedup,
        "steady_speedup_n_vs_1": steady_speedup,
        "speedup_1_vs_plain": one["steps_per_s"] / runs["plain loop"]["steps_per_s"],
        "machine_ceiling_n_plain_vs_plain": hw,
        "paper_40k_minutes": eta_hours * 60,
    }, indent=2) + "\n")
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
