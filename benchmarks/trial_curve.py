"""One RL trial outside the sweep, printing its learning curve: the runs of docs/decisions.md.

Builds the trial exactly as the sweep does (its method's ``build_config``, from the
effective params, the task's trained skill model, or ``--model``) and trains it in this process, without Tune,
checkpoints, MLflow or DVC outputs, so it can run beside a ``make run`` without touching its
files. Every ``--eval-every`` iterations it evaluates as the sweep does (``--episodes`` seeded
episodes, deterministic and stochastic) and prints one line per iteration with the per-level
critic statistics. ``--set`` overrides any parameter (YAML values); ``--out`` writes the curve
as JSON after each evaluation (with those statistics; ``benchmarks/plot_curves.py`` plots it).

    .venv/bin/python benchmarks/trial_curve.py --task block_collect --method reskill --seed 0 \\
        --env-steps 100000 --episodes 100 --set rl.high.lr=1e-3 --out /tmp/curve.json
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import yaml

from pipeline.config import Params, load_params
from pipeline.data.shards import write_json_atomic
from pipeline.rl.methods import METHODS
from pipeline.rl.trial import Trial

STATISTICS = ("vf_explained_var_before_update", "value_target_mean", "advantage_std",
              "mean_kl_loss", "approx_kl", "policy_sgd_steps", "entropy",
              "alpha_value", "logps", "qf_mean")  # the last three: SAC's


def override(params: dict, assignment: str) -> None:
    key, sep, value = assignment.partition("=")
    if not sep:
        raise SystemExit(f"--set {assignment!r}: expected KEY=VALUE, e.g. rl.high.lr=1e-3")
    *path, last = key.split(".")
    node = params
    for part in path:
        if not isinstance(node.get(part), dict):
            raise SystemExit(f"--set {assignment!r}: {key} is not a parameter")
        node = node[part]
    if last not in node:
        raise SystemExit(f"--set {assignment!r}: {key} is not a parameter")
    node[last] = yaml.safe_load(value)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--task", default="block_collect", help="rl.tasks name")
    parser.add_argument("--method", default="reskill", choices=list(METHODS))
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--env-steps", type=int, default=None, help="default: the task's rl.env_steps x env_steps_factor")
    parser.add_argument("--eval-every", type=int, default=10, help="iterations")
    parser.add_argument("--episodes", type=int, default=None, help="default: rl.evaluation.episodes")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    parser.add_argument("--out", type=Path, default=None)
    parser.add_argument("--model", type=Path, default=None,
                        help="skill model file to use instead of the task's trained one (a variant)")
    args = parser.parse_args()

    raw = load_params().model_dump(mode="json")
    for assignment in args.set:
        override(raw, assignment)
    params = Params.model_validate(raw)
    if args.task not in params.rl.tasks:
        parser.error(f"--task {args.task!r}: not in rl.tasks ({', '.join(params.rl.tasks)})")
    budget = args.env_steps or params.rl.env_steps_of(args.task)
    episodes = args.episodes or params.rl.evaluation.episodes

    import torch

    from pipeline.rl.evaluation.evaluate import evaluate
    from pipeline.rl.methods import get_method
    from pipeline.rl.envs.skill_policy import FrozenSkills
    from pipeline.rl.stage import check_inputs
    from pipeline.rl.sweep.run import _flat_metrics, evaluate_variants
    from pipeline.runtime import init_ray

    torch.set_num_threads(1)
    init_ray(1)
    model = args.model or check_inputs(params, args.task)
    if not model.is_file():
        parser.error(f"--model {model}: no such file")
    blob = FrozenSkills.from_file(model).to_config()
    method = get_method(args.method)
    algo = method.build_config(Trial(params, args.task, args.seed, blob)).build_algo()
    agents = sorted(method.modules(algo))
    eval_config = method.env_config(Trial(params, args.task, params.rl.evaluation.seed, blob))
    curve, steps, iteration, started = [], 0.0, 0, time.perf_counter()
    while steps < budget:
        result = algo.train()
        metrics = _flat_metrics(result, agents, steps)
        steps, iteration = metrics["env_steps"], iteration + 1
        learners = result.get("learners", {})
        stats = {a: {k: round(float(learners[a][k]), 3) for k in STATISTICS if k in learners.get(a, {})}
                 for a in agents}
        line = (f"it {iteration} steps {steps:.0f} train_success {metrics['train_success_rate']:.3f} "
                f"w {metrics['residual_weight']:.3f} {time.perf_counter() - started:.0f}s {stats}")
        if iteration % args.eval_every == 0 or steps >= budget:
            outcome = evaluate(method, eval_config, method.modules(algo), episodes,
                               params.rl.evaluation.seed, gate=metrics["residual_weight"],
                               batch_envs=params.rl.evaluation.batch_envs)
            # the task's evaluate_on variants (ComplexHook's held-out objects), as the sweep's final evaluation
            variants = (evaluate_variants(params, args.task, method, algo, eval_config,
                                          metrics["residual_weight"])
                        if params.rl.tasks[args.task].evaluate_on else {})
            curve.append({"env_steps": steps, "success_rate": outcome["success_rate"],
                          "stochastic_success_rate": outcome["stochastic_success_rate"],
                          "successes": outcome["successes"],
                          "variants": {name: {"success_rate": v["success_rate"], "successes": v["successes"]}
                                       for name, v in variants.items()},
                          "train_success_rate": metrics["train_success_rate"],
                          "wall_s": round(time.perf_counter() - started, 1), "learners": stats})
            line += (f" | eval deterministic {outcome['success_rate']:.3f} "
                     f"stochastic {outcome['stochastic_success_rate']:.3f}"
                     + "".join(f" {name} {v['success_rate']:.3f}" for name, v in variants.items()))
            if args.out:
                run_args = vars(args) | {"out": str(args.out), "model": str(model)}
                write_json_atomic(args.out, {"args": run_args, "curve": curve})
        print(line, flush=True)
    algo.stop()


if __name__ == "__main__":
    main()
