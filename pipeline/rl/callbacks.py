"""RLlib callbacks of the hierarchy: real env-step counting, task success, and the residual gate.

RLlib counts a ``MultiAgentEnv.step`` as one env step, the high level's decision steps included;
the paper's budgets count task (physics) steps. The env reports ``task_steps`` in its infos and
we sum them into ``env_runners/task_env_steps_lifetime``. After every training iteration the
driver turns that lifetime count (summed over all env runners) into w and sends it to every env
runner's envs, so the gate is global, not per worker.
"""

from __future__ import annotations

from ray.rllib.callbacks.callbacks import RLlibCallback

from pipeline.rl.gate import residual_weight
from pipeline.rl.hierarchy import HIGH

TASK_STEPS = "task_env_steps_lifetime"
SUCCESS = "task_success_rate"


def _set_weight_on_runner(env_runner, w: float) -> None:
    env = getattr(env_runner, "env", None)
    if env is None:  # e.g. a runner that has not built its env
        return
    env = env.unwrapped
    for sub_env in getattr(env, "envs", None) or [env]:
        sub_env = getattr(sub_env, "unwrapped", sub_env)
        if hasattr(sub_env, "set_residual_weight"):
            sub_env.set_residual_weight(w)


def make_callbacks(gate_centre: float, gate_growth: float, success_window: int) -> type:
    """A callback class bound to the gate's parameters (RLlib instantiates it without args)."""

    class ReSkillCallbacks(RLlibCallback):
        def on_episode_step(self, *, episode, metrics_logger=None, **kwargs):
            infos = episode.get_infos(-1)
            steps = max((info.get("task_steps", 0) for info in infos.values()), default=0)
            if steps and metrics_logger is not None:
                metrics_logger.log_value(TASK_STEPS, steps, reduce="lifetime_sum")

        def on_episode_end(self, *, episode, metrics_logger=None, **kwargs):
            last = episode.get_infos(-1).get(HIGH, {})
            if metrics_logger is not None:
                metrics_logger.log_value(
                    SUCCESS, float(last.get("is_success", False)), reduce="mean",
                    window=success_window,
                )

        def on_train_result(self, *, algorithm, result, **kwargs):
            steps = float(result.get("env_runners", {}).get(TASK_STEPS, 0.0))
            w = residual_weight(steps, gate_centre, gate_growth)
            algorithm.env_runner_group.foreach_env_runner(
                lambda runner: _set_weight_on_runner(runner, w), local_env_runner=True
            )
            result["residual_weight"] = w

    return ReSkillCallbacks
