"""Plot the learning curves that ``benchmarks/trial_curve.py --out`` wrote, one figure for several runs.

Each run is one line of deterministic success against task steps, with the 95 % Wilson interval
of its evaluation episodes as a band (the interval of one trial's evaluations, not over seeds),
and its stochastic success as a dotted line. ``--reference`` draws a horizontal line, e.g. the
scripted controller's success from ``reports/summary.md``.

    .venv/bin/python benchmarks/plot_curves.py default=curve_s0.json "terminal=curve_t0.json" \\
        --reference "push controller=0.65" --title "slippery_push, reskill_sac" --out curves.png
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from pipeline.controllers.evaluate import wilson_interval


def load_curve(path: Path) -> tuple[dict, list[dict]]:
    """The run's arguments and its evaluation points; a clear error for anything else."""
    try:
        run = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as error:
        raise SystemExit(f"{path}: not a readable trial_curve.py --out file ({error})") from None
    curve = run.get("curve") if isinstance(run, dict) else None
    if not curve or not all({"env_steps", "success_rate"} <= set(point) for point in curve):
        raise SystemExit(f"{path}: no 'curve' of {{env_steps, success_rate}} points "
                         "(written by benchmarks/trial_curve.py --out)")
    return run.get("args", {}), curve


def parse_labelled(value: str, what: str) -> tuple[str, str]:
    label, sep, rest = value.rpartition("=")
    if not sep:
        return Path(value).stem, value
    if not label:
        raise SystemExit(f"{what} {value!r}: expected LABEL=VALUE")
    return label, rest


def plot(runs: list[tuple[str, dict, list[dict]]], references: list[tuple[str, float]],
         title: str, out: Path) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4.5), dpi=120)
    for label, args, curve in runs:
        steps = [point["env_steps"] for point in curve]
        rates = [point["success_rate"] for point in curve]
        episodes = int(args.get("episodes") or 0)
        (line,) = ax.plot(steps, rates, marker="o", markersize=3, label=label)
        if episodes:
            bands = [wilson_interval(round(rate * episodes), episodes) for rate in rates]
            ax.fill_between(steps, [low for low, _ in bands], [high for _, high in bands],
                            color=line.get_color(), alpha=0.12)
        sampled = [(point["env_steps"], point["stochastic_success_rate"]) for point in curve
                   if point.get("stochastic_success_rate") is not None]
        if sampled:
            ax.plot(*zip(*sampled), linestyle=":", color=line.get_color(), linewidth=1)
    for label, value in references:
        ax.axhline(value, color="black", linestyle="--", linewidth=1, label=label)
    ax.set(title=title, xlabel="task env steps",
           ylabel="success (solid: deterministic, dotted: stochastic)", ylim=(-0.02, 1.02))
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    temporary = out.with_name(f".{out.stem}.tmp{out.suffix}")
    fig.savefig(temporary)
    plt.close(fig)
    temporary.replace(out)
    return out


def main(argv: list[str] | None = None) -> Path:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("runs", nargs="+", metavar="[LABEL=]CURVE.json")
    parser.add_argument("--reference", action="append", default=[], metavar="LABEL=RATE")
    parser.add_argument("--title", default="")
    parser.add_argument("--out", type=Path, required=True, help="image file (.png, .svg, .pdf)")
    args = parser.parse_args(argv)

    references = []
    for value in args.reference:
        label, rate = parse_labelled(value, "--reference")
        try:
            references.append((label, float(rate)))
        except ValueError:
            raise SystemExit(f"--reference {value!r}: {rate!r} is not a success rate") from None
    runs = []
    for value in args.runs:
        label, path = parse_labelled(value, "run")
        runs.append((label, *load_curve(Path(path))))
    out = plot(runs, references, args.title, args.out)
    print(out)
    return out


if __name__ == "__main__":
    main()
