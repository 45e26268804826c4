"""What a method is to the sweep, the evaluation and the report: the ``Method`` plugin.

A method owns its trial: the RLlib algorithm config it trains (from params, task, seed and the
task's skill model), the env that config runs (the ReSkill hierarchy or the bare task), the
modules it is evaluated with and how they act, and the parameters its trials depend on. The
sweep (``pipeline.rl.sweep.run``), evaluation (``pipeline.rl.evaluation.evaluate``), MLflow tracking and the
report know methods only through this class and the registry below.

Importing a method module must stay light (no Ray, no torch at import): ``pipeline.config``
validates ``rl.methods`` against the registry.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from pathlib import Path
from typing import Any

from pipeline.rl.trial import Trial
from pipeline.sections import Problem, Section


class Method(ABC):
    """One entry of ``rl.methods``. Subclass, set ``name`` and ``summary``, implement the
    abstract methods, and ``register`` an instance (README, "Adding a method")."""

    name: str
    """The name in ``rl.methods``, the MLflow tag ``method`` and the report."""
    summary: str
    """One line for the README and the report."""
    relative_cost: float = 1.0
    """Training time per task step relative to ``reskill``'s, as ``benchmarks/rl_throughput.py
    --runs "ReSkill hierarchy" <method>`` prints it: the sweep starts the costliest trials first,
    so that a long trial runs beside short ones instead of alone at the end with the other CPUs
    idle, and ``python -m stages.rl --plan`` prices a sweep with it."""
    owned_sections: tuple[str, ...] = ()
    """Keys of ``rl`` that belong to this method (its own params section, e.g. ``("ppo",)``):
    they are left out of every other method's trial fingerprint, so changing them re-runs only
    the methods that read them."""

    sections: dict[str, Section] = {}
    """The sections of ``rl`` this method defines, by key, with their defaults (``{"ppo":
    PPOLevelParams(...)}``): ``pipeline.config`` adds them to the ``rl`` section when the method
    is registered, so ``params.rl.<key>`` is typed and validated. Methods that share a section
    (the ReSkill family's ``high``) declare it with the same default."""

    def check_params(self, params) -> list[Problem]:
        """What is wrong with the whole parameter file ``params`` for this method, when a sweep
        trains it: settings it reads from other sections that do not fit its own."""
        return []

    @abstractmethod
    def env_config(self, trial: Trial) -> dict[str, Any]:
        """The ``env_config`` of the env this method trains and is evaluated on in ``trial``
        (an evaluation episode: the trial ``with_seed`` of the episode)."""

    @abstractmethod
    def make_env(self, env_config: dict[str, Any]):
        """That env (a ``gymnasium.Env`` or an RLlib ``MultiAgentEnv``), built from
        ``env_config``; evaluation also sets ``residual_weight`` and ``render_mode`` in it."""

    @abstractmethod
    def build_config(self, trial: Trial):
        """The RLlib ``AlgorithmConfig`` of one ``trial`` (task x seed) of this method. Its env must
        count task steps with ``pipeline.rl.envs.task_env.TaskStepCounter`` and its callbacks must
        be ``pipeline.rl.envs.callbacks.make_callbacks`` (budgets and curves use their counts)."""

    @abstractmethod
    def trial_params(self, params, task: str) -> dict[str, Any]:
        """What this method's trials on ``task`` depend on beyond the shared settings (budget,
        evaluation, envs, the task's skill model, ...): its params, and the hash of any input
        file of its own; JSON-able, part of each trial's fingerprint."""

    def required_files(self, params, task: str) -> list[tuple[Path, str]]:
        """Input files a trial on ``task`` needs beyond the task's skill model, each with the
        command that makes it; the RL stage checks them before Ray starts."""
        return []

    def trial_inputs(self, params, task: str) -> dict[str, Any]:
        """The ``required_files`` as data for ``Trial.inputs``: the sweep's driver reads them and
        ships them to the trial, which may run on a machine without them. JSON- or
        torch-picklable; default none."""
        return {}

    def modules(self, algo) -> dict[str, Any]:
        """The trained RLModules by agent id, as the evaluation episodes look them up (a flat
        method: its single module under ``pipeline.rl.evaluation.evaluate.SINGLE_AGENT``)."""
        return {module_id: algo.get_module(module_id) for module_id in sorted(algo.config.policies)}

    def act(self, module, obs, stochastic: bool):
        """One action of ``module`` for one observation (``act_batch`` of a batch of one,
        sampled from torch's global generator)."""
        return self.act_batch(module, obs[None], stochastic)[0]

    def act_batch(self, module, obs, stochastic: bool, streams: list | None = None):
        """Actions (n, action dim) of ``module`` for observations (n, obs dim) through RLlib's
        action-distribution API: ``to_deterministic()`` of its inference distribution, or a
        sample of it. With ``streams`` (one torch generator state per row, advanced in place)
        each row is sampled from its own stream, so an episode's noise does not depend on the
        episodes batched beside it; without, from torch's global generator."""
        import torch
        from ray.rllib.core.columns import Columns

        with torch.no_grad():
            out = module.forward_inference({Columns.OBS: torch.as_tensor(obs, dtype=torch.float32)})
            inputs = out[Columns.ACTION_DIST_INPUTS]
            dist_cls = module.get_inference_action_dist_cls()
            if not stochastic:
                return dist_cls.from_logits(inputs).to_deterministic().sample().numpy()
            if streams is None:
                return dist_cls.from_logits(inputs).sample().numpy()
            return sample_rows(dist_cls, inputs, streams).numpy()


def sample_rows(dist_cls, inputs, streams: list):
    """One sample of ``dist_cls.from_logits(row)`` per row of ``inputs``, row i drawn from the
    torch generator state ``streams[i]`` (advanced in place). The global generator carries
    each draw; callers run inside ``torch.random.fork_rng`` (``pipeline.rl.evaluation.evaluate``)."""
    import torch

    rows = []
    for i in range(inputs.shape[0]):
        torch.set_rng_state(streams[i])
        rows.append(dist_cls.from_logits(inputs[i:i + 1]).sample())
        streams[i] = torch.get_rng_state()
    return torch.cat(rows)


METHODS: dict[str, Method] = {}
"""The registry, by name: the built-ins (``pipeline.rl.methods``) and any ``register``-ed."""


def register(method: Method) -> Method:
    """Add ``method`` to the registry (its name must be new); returns it."""
    if not isinstance(method, Method):
        raise TypeError(f"register() takes a Method instance, got {type(method).__name__}")
    if not getattr(method, "name", None):
        raise ValueError(f"{type(method).__name__} has no name")
    if method.name in METHODS and METHODS[method.name] is not method:
        raise ValueError(f"a method named {method.name!r} is already registered")
    known = method_sections()
    for key, default in method.sections.items():
        if key in known and known[key] != default:
            raise ValueError(f"{method.name}'s section rl.{key} = {default!r} differs from the one "
                             f"another method declares: {known[key]!r}")
    METHODS[method.name] = method
    return method


def unregister(name: str) -> None:
    """Remove a registered method (tests that register toy methods clean up with it)."""
    METHODS.pop(name, None)


def method_sections() -> dict[str, Section]:
    """Every registered method's sections of ``rl``, by key, with their defaults."""
    return {key: default for method in METHODS.values() for key, default in method.sections.items()}


def get_method(name: str) -> Method:
    try:
        return METHODS[name]
    except KeyError:
        raise ValueError(f"unknown method {name!r}; allowed: {', '.join(METHODS)}") from None
