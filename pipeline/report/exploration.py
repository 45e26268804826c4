"""The report's exploration part: Table 1 (ours beside the paper's) and Figure 6 from
``results/exploration.json`` (dvc stage ``exploration``, ``pipeline.exploration.tables``)."""

from __future__ import annotations

from pathlib import Path

FIGURE = "exploration.png"
LABELS = {"skill_prior": "skill prior", "skill_space": "skill space",
          "behaviour_prior": "behaviour prior", "gaussian": "Gaussian"}


def table_lines(results: dict) -> list[str]:
    """Markdown: one row per strategy, its method, the overall, per-seed and per-task shares,
    the paper's."""
    strategies = results["strategies"]
    tasks = list(next(iter(strategies.values()))["tasks"]) if strategies else []
    steps = results["params"]["steps"]
    seeds = results["params"].get("seeds", [results["params"].get("seed", 0)])
    lines = [f"Share of the task steps that move a task object, in the first {steps:,} task steps "
             "of each strategy's own untrained policy acting as in training (spread evenly over "
             f"the tasks, the same start states for every strategy), for each of {len(seeds)} "
             "draws of the networks (seeds); the paper's Table 1 beside it (its first 20k "
             "training steps, over its tasks). Overall: the share over every seed and its 95% "
             "bootstrap interval (seeds resampled, then episodes within each, stratified by "
             "task).", "",
             "| strategy | method | ours, overall | per seed | " + " | ".join(tasks) + " | paper |",
             "| --- | --- | --- | --- | " + " | ".join("---" for _ in tasks) + " | --- |"]
    for strategy, entry in strategies.items():
        per_task = " | ".join(f"{entry['tasks'][t]['share']:.2%}" for t in tasks)
        per_seed = " / ".join(f"{share:.1%}" for share in entry.get("share_per_seed", []))
        paper = f"{entry['paper_share']:.2%}" if entry.get("paper_share") is not None else "-"
        interval = entry.get("share_ci")  # results written before it existed have none
        overall = f"{entry['share']:.2%}" + (
            f" [{interval[0]:.1%}, {interval[1]:.1%}]" if interval else "")
        lines.append(f"| {LABELS.get(strategy, strategy)} | `{entry['method']}` | "
                     f"{overall} | {per_seed or '-'} | {per_task} | {paper} |")
    return lines


def plot_exploration(results: dict, path: Path) -> Path | None:
    """Figure 6: per strategy, the gripper's (solid) and the first object's (dashed) paths seen
    from above, on the figure task's first episodes (one colour per start state)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    task = results["params"]["figure_task"]
    strategies = results["strategies"]
    if not strategies:
        return None
    fig, axes = plt.subplots(1, len(strategies), figsize=(3.2 * len(strategies), 4.0), dpi=120,
                             squeeze=False)
    points = [p[:2] for entry in strategies.values()
              for trace in entry["tasks"].get(task, {}).get("traces", [])
              for p in trace["gripper"] + [objects[0] for objects in trace["objects"]]]
    limits = _square_limits(points) if points else None
    colours = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for ax, (strategy, entry) in zip(axes[0], strategies.items()):
        for k, trace in enumerate(entry["tasks"].get(task, {}).get("traces", [])):
            colour = colours[k % len(colours)]
            gripper = [p[:2] for p in trace["gripper"]]
            block = [objects[0][:2] for objects in trace["objects"]]
            ax.plot(*zip(*gripper), color=colour, linewidth=1)
            ax.plot(*zip(*block), color=colour, linewidth=2, linestyle="--")
            ax.plot(*block[0], marker="s", color=colour, markersize=5)
            ax.plot(*gripper[0], marker="o", color=colour, markersize=4)
        share = entry["tasks"].get(task, {}).get("share")
        ax.set_title(f"{LABELS.get(strategy, strategy)} ({entry['method']})\n"
                     + (f"moves an object in {share:.1%} of steps" if share is not None else ""),
                     fontsize=8)
        ax.set_xlabel("x (m)")
        if limits is not None:  # the same square window in every panel
            ax.set_xlim(limits[0]), ax.set_ylim(limits[1])
        ax.set_aspect("equal", adjustable="box")
        ax.grid(alpha=0.3)
    axes[0][0].set_ylabel("y (m)")
    fig.suptitle(f"Exploration from the same start states, {task}: gripper (solid), object "
                 "(dashed; square = start)", fontsize=9)
    fig.tight_layout(rect=(0, 0, 1, 0.94))
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path)
    plt.close(fig)
    return path


def _square_limits(points: list, margin: float = 0.05) -> tuple[tuple, tuple]:
    """x and y limits of one square window holding every point, ``margin`` m around them."""
    xs, ys = [p[0] for p in points], [p[1] for p in points]
    half = max(max(xs) - min(xs), max(ys) - min(ys)) / 2 + margin
    cx, cy = (max(xs) + min(xs)) / 2, (max(ys) + min(ys)) / 2
    return (cx - half, cx + half), (cy - half, cy + half)
