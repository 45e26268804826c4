"""RLlib callbacks of every method: real env-step counting, task success, and the residual gate.

RLlib counts a ``MultiAgentEnv.step`` as one env step, the high level's decision steps included;
the paper's budgets count task (physics) steps. Every method's task is wrapped in
``pipeline.rl.envs.task_env.TaskStepCounter``, and after every
``sample()`` each env runner adds its envs' new task steps to
``env_runners/task_env_steps_lifetime`` (once per sample: a per-step callback cost ~3% of the
hierarchy's throughput). After every training iteration the driver turns that lifetime count
(summed over all env runners) into w and sends it to every env runner's envs, so the gate is
global, not per worker. Flat methods have no gate (``make_callbacks(None, ...)``).
"""

from __future__ import annotations

from ray.rllib.callbacks.callbacks import RLlibCallback

from pipeline.rl.envs.hierarchy import HIGH
from pipeline.rl.envs.task_env import task_step_counters

TASK_STEPS = "task_env_steps_lifetime"
SUCCESS = "task_success_rate"


def _sub_envs(env_runner) -> list:
    """The runner's sub-envs, unwrapped (none for a runner that has not built its env)."""
    env = getattr(env_runner, "env", None)
    if env is None:
        return []
    env = env.unwrapped
    return [getattr(e, "unwrapped", e) for e in (getattr(env, "envs", None) or [env])]


def _hierarchy_envs(env_runner) -> list:
    """The runner's ``ReSkillEnv`` instances (none for a flat method's runner)."""
    return [e for e in _sub_envs(env_runner) if hasattr(e, "set_residual_weight")]


def _counters(env_runner) -> list:
    """The ``TaskStepCounter`` of each of the runner's sub-envs, flat or hierarchical."""
    env = getattr(env_runner, "env", None)
    if env is None:
        return []
    return list(task_step_counters(env.unwrapped))


def _set_weight_on_runner(env_runner, w: float) -> None:
    for env in _hierarchy_envs(env_runner):
        env.set_residual_weight(w)


def _set_weight_on_learner(learner, w: float) -> None:
    if hasattr(learner, "set_residual_weight"):
        learner.set_residual_weight(w)


def make_callbacks(gate, success_window: int) -> type:
    """A callback class bound to the gate's parameters (``rl.gate``, or None for a method
    without a residual gate; RLlib instantiates the class without arguments)."""

    class ReSkillCallbacks(RLlibCallback):
        def on_environment_created(self, *, env_runner=None, **kwargs):
            for counter in _counters(env_runner):  # RLlib's env checker stepped them
                counter.take_task_steps()

        def on_sample_end(self, *, env_runner=None, metrics_logger=None, **kwargs):
            steps = sum(counter.take_task_steps() for counter in _counters(env_runner))
            if metrics_logger is not None:
                metrics_logger.log_value(TASK_STEPS, steps, reduce="lifetime_sum")

        def on_episode_end(self, *, episode, metrics_logger=None, **kwargs):
            infos = episode.get_infos(-1)  # multi-agent: per agent; single-agent: the info
            last = infos.get(HIGH, infos)
            if metrics_logger is not None:
                metrics_logger.log_value(
                    SUCCESS, float(last.get("is_success", False)), reduce="mean",
                    window=success_window,
                )

        def on_train_result(self, *, algorithm, result, **kwargs):
            if gate is None:
                return
            steps = float(result.get("env_runners", {}).get(TASK_STEPS, 0.0))
            w = gate.weight(steps)
            algorithm.env_runner_group.foreach_env_runner(
                lambda runner: _set_weight_on_runner(runner, w), local_env_runner=True
            )
            if algorithm.learner_group is not None:  # learners that follow the gate (SAC's)
                algorithm.learner_group.foreach_learner(lambda learner: _set_weight_on_learner(learner, w))
            result["residual_weight"] = w

    return ReSkillCallbacks
