"""Parameters of the skill model (``params.yaml`` section ``skills``): the VAE, the priors, their
training, the exploration measure and the skill-space figure (``pipeline.skills``).

Architecture defaults follow the paper's appendix (REFERENCE.md section 5); where the reference
code differs, the field's docstring says so. The training budget (epochs, windows) is the
laptop scale here; params/paper.yaml sets the paper's 200 epochs.
"""

from __future__ import annotations

from typing import Annotated, Literal

from pydantic import Field

from pipeline.sections import (
    NonNegativeFloat,
    PositiveFloat,
    PositiveInt,
    Problem,
    Section,
)


class SkillsExplorationParams(Section):
    """The exploration measure behind the paper's Table 1 (pipeline/skills/exploration.py)."""

    steps: PositiveInt = 10000
    """Env steps per strategy (prior / skill space / Gaussian), split evenly over the data set's
    envs (the paper counts the first 20k steps of RL training). At 4000 steps two runs of the
    same model differed by ~2 points: episodes make the steps far from independent."""
    threshold: PositiveFloat = 0.001
    """An env step 'moves a task object' when a task object's position changes by more than
    this (m) during the step."""
    envs: dict[str, list[str]] = {
        "block": ["ReSkill/SlipperyPush-v0", "ReSkill/TableCleanup-v0", "ReSkill/PyramidStack-v0"],
        "hook": ["ReSkill/ComplexHook-v0"],
    }
    """Downstream envs whose reset states start the exploration, per data set."""
    objects: dict[str, list[str]] = {"block": ["object_pos"], "hook": ["object_pos", "hook_pos"]}
    """Task objects per data set: names of position slices in ``pipeline.envs.layout``."""


class SkillsFigureParams(Section):
    """The skill-space figure (the paper's Figure 4; pipeline/skills/figures.py)."""

    method: Literal["tsne", "pca"] = "tsne"
    points: PositiveInt = 500
    """Points per group (embedded data skills, N(0, I) samples, prior samples)."""
    states: PositiveInt = 3
    """Single states whose prior samples are drawn as their own groups."""


class SkillsParams(Section):
    horizon: PositiveInt = 10
    """Skill horizon H (steps per window); the paper and the reference: 10."""
    latent_dim: PositiveInt = 4
    encoder_lstm_hidden: PositiveInt = 128
    """One-layer LSTM over the H concatenated (state, action) pairs."""
    encoder_mlp: list[PositiveInt] = Field(default=[64, 32], min_length=1)
    """Hidden sizes of the MLP on the final LSTM state (then a 2 x latent head): 128-64-32-8."""
    decoder_mlp: list[PositiveInt] = Field(default=[32, 64, 128], min_length=1)
    """Hidden sizes of the closed-loop decoder on (s_t, z) (the encoder's MLP mirrored)."""
    activation: Literal["relu", "leaky_relu"] = "leaky_relu"
    """The paper says ReLU; the reference code uses LeakyReLU."""
    batch_norm: bool = True
    """Batch norm after every hidden linear layer of the encoder MLP and the decoder."""
    beta: NonNegativeFloat = 1e-4
    """KL weight. Paper: beta in [0, 1] (no value given); reference code: 1e-8."""
    action_target: dict[str, Literal["controller", "executed"]] = Field(
        default={"block": "controller", "hook": "executed"})
    """Per data set, the action the VAE encodes and its decoder reconstructs at each (noisy)
    state: ``controller``, the controller's own action before the noise, a DART-style label
    (the decoder learns the controller's correction at the states the noise leads to, not the
    noise), or ``executed``, controller plus Perlin noise (paper and reference;
    ``params/paper.yaml``). Measured at 60k task steps (docs/decisions.md#action-target): BlockCollect
    ``reskill_no_residual`` 0.90 with ``controller`` against 0.63; ComplexHook ``reskill``
    0.12 with ``controller`` against 0.30, hence one value per data set."""
    flow_layers: PositiveInt = 4
    """Affine coupling layers of the conditional real NVP (alternating halves)."""
    flow_hidden: PositiveInt = 512
    flow_hidden_layers: PositiveInt = 2
    """Scale and shift nets: this many hidden layers of ``flow_hidden`` units each."""
    flow_scale_clamp: PositiveFloat = 3.0
    """Log-scales are soft-clamped to (-c, c) with c * tanh(. / c) for stability (the flow's
    and the Gaussian prior's log standard deviations)."""
    gaussian_prior_hidden: list[PositiveInt] = Field(default=[128] * 7, min_length=1)
    """SPiRL's Gaussian skill prior p(z | s), trained beside the flow (method ``spirl``): hidden
    sizes of its MLP (LeakyReLU). SPiRL: ``n_prior_net_layers`` 6 of ``nz_mid_prior`` 128, which
    in its code means 8 linear layers, i.e. 7 hidden ones (../shared/REFERENCE.md section 8)."""
    gaussian_prior_loss: Literal["nll", "kl"] = "nll"
    """How the Gaussian prior is fitted to the encoder's posterior q (detached either way): the
    NLL of the sampled z (SPiRL's default) or KL(sg(q) || p) (SPiRL's alternative)."""
    action_prior_hidden: PositiveInt = 128
    """PaRRot's behaviour prior p(a | s), a conditional real NVP over single actions trained
    beside the flow on steps of the windows (method ``parrot``): units of its scale and
    shift nets (``flow_layers`` couplings, ``flow_hidden_layers`` hidden layers each). Smaller
    than the skill flow's 512: it may see up to H times the samples per batch."""
    action_prior_steps_per_window: PositiveInt = 1
    """(s_t, a_t) pairs per window the action prior fits per batch (at most ``horizon``; H =
    every step). On every step it took a third of the skills stage's training time (docs/skills.md);
    one per window (offsets spread over the batch) keeps the others' weights bit for bit."""
    lr: PositiveFloat = 1e-3
    """Adam learning rate of the VAE. Paper and reference: 1e-4 (params/paper.yaml, with 200
    epochs); 1e-3 reached a lower validation loss within the laptop budget (docs/decisions.md#skills-lr)."""
    prior_lr: PositiveFloat = 1e-3
    """Adam learning rate of the prior. Paper: 1e-4; reference code: 1e-3 with exponential decay."""
    prior_lr_decay: Annotated[float, Field(gt=0, le=1)] = 1.0
    """Multiplicative prior learning-rate decay per epoch (1 = none, the paper)."""
    batch_size: PositiveInt = 128
    epochs: PositiveInt = 40
    """Paper/reference: 200 (params/paper.yaml)."""
    windows_per_trajectory: PositiveInt = 4
    """Random H-step windows drawn per training trajectory per epoch (the reference: one)."""
    val_fraction: Annotated[float, Field(gt=0, lt=1)] = 0.1
    """Share of trajectories (not windows) held out for validation."""
    val_windows: PositiveInt = 5000
    """At most this many validation windows, drawn once (seeded) from the held-out trajectories."""
    normalize_observations: bool = True
    """Standardise states with training-set mean/std stored in the model (reference: none)."""
    torch_threads: PositiveInt | None = 2
    """torch intra-op threads; null = torch's default (all cores). 2 threads train 1.5x faster
    than 1 on an idle 2-core machine but ~7x slower when other processes load it
    (benchmarks/skills_throughput.py). ``dvc repro`` runs one stage at a time, so the default
    is 2; set 1 to train beside other jobs. Results are repeatable for a fixed count."""
    exploration: SkillsExplorationParams = SkillsExplorationParams()
    figure: SkillsFigureParams = SkillsFigureParams()

    def cross_checks(self, root: Section) -> list[Problem]:
        datasets = set(root.collect.datasets)
        problems: list[Problem] = []
        for field in ("envs", "objects"):
            for name, value in getattr(self.exploration, field).items():
                if name not in datasets:
                    problems.append((f"skills.exploration.{field}.{name}", value,
                                     f"unknown data set; allowed: {', '.join(sorted(datasets))}"))
        if set(self.action_target) != datasets:
            problems.append(("skills.action_target", self.action_target,
                             f"needs one entry per data set: {', '.join(sorted(datasets))}"))
        if self.action_prior_steps_per_window > self.horizon:
            problems.append(("skills.action_prior_steps_per_window",
                             self.action_prior_steps_per_window,
                             f"must not exceed skills.horizon ({self.horizon}): a window "
                             "holds that many steps"))
        if self.horizon > root.collect.horizon:
            problems.append(("skills.horizon", self.horizon,
                             f"must not exceed collect.horizon ({root.collect.horizon}): only "
                             "trajectories longer than collect.horizon are kept, and every one "
                             "must hold a whole skill window"))
        return problems
