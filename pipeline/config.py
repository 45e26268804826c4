"""Typed parameters: the one place that reads ``params.yaml`` and rejects bad input.

``params.yaml`` holds the default (laptop) scale. ``params/<scale>.yaml`` files are overlays: they
may only change keys that ``params.yaml`` already has, and the top-level ``scale`` key picks which
overlay is merged in (``make run SCALE=smoke`` sets it). Every section is a frozen pydantic model
that forbids unknown keys, so a typo anywhere stops a stage before any work starts, with a message
that names the key, the value and what is allowed.

Sections are added by the part of the pipeline that owns them; keep each one next to its siblings
in the order the data flows (run, envs, noise, collect, skills, rl, report).
"""

from __future__ import annotations

import argparse
import re
import sys
from pathlib import Path
from typing import Annotated, Any, Literal

import yaml
from pydantic import BaseModel, Field, ValidationError, field_validator, model_validator

from pipeline.envs.params import EnvsParams
from pipeline.sections import (  # noqa: F401  (re-exported)
    NonNegativeFloat,
    NonNegativeInt,
    PositiveFloat,
    PositiveInt,
    Section,
    UnitFloat,
)

REPO_ROOT = Path(__file__).resolve().parent.parent
DEFAULT_PARAMS = REPO_ROOT / "params.yaml"
SCALES = ("default", "smoke", "paper")

# ---------------------------------------------------------------------------------------------
# run: what every stage shares
# ---------------------------------------------------------------------------------------------


class RunParams(Section):
    seed: NonNegativeInt = 0
    """Root seed; every stage derives its own streams from it (numpy SeedSequence spawn keys)."""
    num_cpus: PositiveInt | None = None
    """CPUs for the embedded Ray cluster; null = all of this machine. Ignored with RAY_ADDRESS."""


# ---------------------------------------------------------------------------------------------
# envs: task parameters of the six environments, next to the envs (pipeline/envs/params.py)
# ---------------------------------------------------------------------------------------------

# EnvsParams and the task classes it composes live in pipeline/envs/params.py, next to the envs.


# ---------------------------------------------------------------------------------------------
# noise + collect: Perlin noise and the collection stage (pipeline/noise.py, pipeline/collect.py)
# ---------------------------------------------------------------------------------------------

class NoiseParams(Section):
    """Seeded 1-D Perlin noise added to the controllers' actions (pipeline/noise.py).

    Default chosen by measuring skill diversity (README, "Data collection"). The reference code's
    setting is ``octaves=3, period=1000, amplitude=0.5, random_phase=false``: sampled at
    step/1000 it is a drift of a few hundredths of an action unit per episode.
    """

    octaves: PositiveInt = 2
    """Octaves summed; octave k runs 2**k times faster with weight persistence**k."""
    period: PositiveFloat = 20.0
    """Env steps per noise period of the first (slowest) octave."""
    amplitude: NonNegativeFloat = 0.2
    """Peak absolute noise in action units (the octave sum is normalised to [-1, 1] first)."""
    persistence: PositiveFloat = 0.5
    """Weight ratio between consecutive octaves."""
    random_phase: bool = True
    """Start each octave and channel at a random point of its lattice (false: at a lattice
    point, where Perlin noise is 0: the noise then starts at 0 as in the reference code)."""
    channels: list[bool] = Field(default=[True, True, True, False], min_length=1)
    """Per action channel: add noise or not (x, y, z on; the gripper off)."""


class DatasetParams(Section):
    """One collected data set: the env it is collected in and the controllers that act."""

    env: str
    """Gymnasium id of the collection env (``pipeline.envs.ENV_IDS``)."""
    controllers: dict[str, PositiveFloat] = Field(min_length=1)
    """Controller name (``pipeline.controllers.CONTROLLERS``) -> relative weight of being
    drawn for an episode (the paper: push and pick-and-place with probability 1/2 each)."""
    episodes: PositiveInt
    """Episodes to run (kept trajectories are fewer, see ``collect.horizon``/``keep_failed``)."""
    carry_height: Annotated[tuple[NonNegativeFloat, NonNegativeFloat], Field(strict=False)] = (
        0.03, 0.03)
    """(low, high), m: how far above the table ``pick_and_place`` carries the block, drawn
    uniformly per episode. The paper's controller never lifts it more than 3 cm (why it fails
    on TableCleanup and PyramidStack); the reference's carries it 10 cm above the goal and
    drops it. Higher carries put lifts in the data that the downstream tasks need."""

    @field_validator("carry_height")
    @classmethod
    def _an_interval(cls, value: tuple[float, float]) -> tuple[float, float]:
        if value[0] > value[1]:
            raise ValueError("low must not exceed high")
        return value


class CollectParams(Section):
    datasets: dict[str, DatasetParams] = {
        "block": DatasetParams(
            env="ReSkill/BlockCollect-v0",
            controllers={"push": 1.0, "pick_and_place": 1.0},
            episodes=4000,
        ),
        "hook": DatasetParams(env="ReSkill/HookCollect-v0", controllers={"hook": 1.0}, episodes=2000),
    }
    """The data sets; ``collect@<name>`` in dvc.yaml runs one of them."""
    horizon: PositiveInt = 10
    """Skill horizon H: a trajectory is kept only if it is longer than H steps."""
    keep_failed: bool = True
    """Keep trajectories whose episode did not succeed (they carry ``success = false``)."""
    steps_after_success: NonNegativeInt | None = 20
    """Steps recorded after the first successful step: 0 ends the trajectory there (this
    project's old behaviour), null runs to the time limit. Success is judged at the last step
    with the object at rest, so the skills must see the controllers settle and release at the
    goal; the default 2H shows them that."""
    episodes_per_shard: PositiveInt = 1000
    """Episode indices per Parquet shard (fixed contiguous ranges; the unit of resumption)."""
    episodes_per_task: PositiveInt = 5
    """Episodes per unit of work sent to an actor (scheduling only, not the data)."""
    num_actors: PositiveInt | None = None
    """Collection actors; null = one per CPU of the Ray cluster. Does not change the data."""


# ---------------------------------------------------------------------------------------------
# skills: VAE skill embedding + conditional real NVP skill prior (pipeline/skills)
# ---------------------------------------------------------------------------------------------

# Architecture defaults follow the paper's appendix (REFERENCE.md section 5); where the reference
# code differs, the field's docstring says so. The training budget (epochs, windows) is the
# laptop scale here; params/paper.yaml sets the paper's 200 epochs.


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
    ``params/paper.yaml``). Measured at 60k task steps (docs/learning.md 5g): BlockCollect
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
    epochs); 1e-3 reached a lower validation loss within the laptop budget (README)."""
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


# ---------------------------------------------------------------------------------------------
# bc: behaviour cloning on a collection data set, for the bc_finetune baseline (pipeline/rl/bc.py)
# ---------------------------------------------------------------------------------------------


class BCParams(Section):
    hidden: list[PositiveInt] = Field(default=[64, 64], min_length=1)
    """Tanh MLP of the policy's mean; must equal ``rl.bc_finetune.hidden`` (it is fine-tuned)."""
    epochs: PositiveInt = 20
    lr: PositiveFloat = 1e-3
    """Adam."""
    batch_size: PositiveInt = 256
    val_fraction: Annotated[float, Field(gt=0, lt=1)] = 0.1
    """Share of trajectories held out for the validation MSE (the best epoch is kept)."""


# ---------------------------------------------------------------------------------------------
# rl: the hierarchical ReSkill agent on RLlib (pipeline/rl)
# ---------------------------------------------------------------------------------------------

# PPO of both levels. Paper (appendix; SpinningUp's PPO): clip 0.2, gamma 0.99, lambda 0.97,
# policy lr 3e-4, value lr 1e-3, 64x64 tanh MLPs, state-independent log-std. Reference code:
# clip 0.3, policy lr 1e-4. RLlib's PPO is minibatch SGD with an adaptive KL penalty, not
# SpinningUp's full-batch update with KL early stopping (STACK.md), hence the extra knobs.


class PPOLevelParams(Section):
    """One level's policy network and PPO loss settings."""

    lr: PositiveFloat = 3e-4
    """Policy learning rate. Paper 3e-4; reference code 1e-4."""
    vf_lr: PositiveFloat = 1e-3
    """Value-function learning rate (its own Adam, ``pipeline.rl.learner``). Paper 1e-3."""
    clip_param: PositiveFloat = 0.2
    """Paper 0.2; reference code 0.3."""
    gamma: UnitFloat = 0.99
    gae_lambda: UnitFloat = 0.97
    entropy_coeff: NonNegativeFloat = 0.0
    vf_loss_coeff: PositiveFloat = 1.0
    vf_clip_param: PositiveFloat | None = None
    """RLlib clamps the *squared* value error at this (a sample further off than its square root
    gives the critic no gradient); null = no clamp, as SpinningUp and the reference code. RLlib's
    default 10 kept the critics from ever fitting success returns."""
    kl_coeff: NonNegativeFloat = 0.2
    """Initial weight of RLlib's adaptive KL penalty (0 = none: the clipped objective alone, as
    the reference code, whose KL early stop at 0.3 rarely fires). Without it the high level
    learned faster at 60k steps on BlockCollect, and its policy collapsed (entropy 5.7 -> -8,
    KL 10-30 per iteration) in a 1M-step SlipperyPush run (docs/learning.md)."""
    kl_target: PositiveFloat = 0.01
    """KL the adaptive penalty steers towards (unused when ``kl_coeff`` is 0)."""
    kl_early_stop: PositiveFloat | None = None
    """SpinningUp's rule (the paper's PPO): this level makes no more policy steps in an
    iteration once its approximate KL to the sampling policy, mean(logp_old - logp) over its
    minibatches of the last epoch, passes this; its critic keeps training (SpinningUp: 1.5 x
    target_kl 0.01; reference code: 1.5 x 0.2). null = every epoch runs (RLlib's behaviour)."""
    minibatch_size: PositiveInt = 250
    """Samples of this level per SGD step; each level makes ``num_epochs`` passes over its own
    batch (``pipeline.rl.learner``). The high level has ~1/H of the residual's samples."""
    num_epochs: PositiveInt = 10
    """Shuffled passes over this level's own batch per iteration (``pipeline.rl.learner``)."""
    hidden: list[PositiveInt] = Field(default=[64, 64], min_length=1)
    log_std_init: float = 0.0
    mean_init_scale: PositiveFloat = 1.0
    """Scale of the policy's last layer at init (small = mean starts near zero)."""


class ResidualPPOParams(PPOLevelParams):
    """The residual's PPO: a level's settings plus how its exploration noise is drawn."""

    noise_correlation: UnitFloat | None = None
    """How the residual's exploration noise is drawn over a skill (``pipeline.rl.hierarchy``).
    null: RLlib samples a fresh Gaussian at every step, as the paper (independent noise of std
    0.08 averages out over a skill, so a consistent correction is rarely tried). A value rho:
    the env draws the noise n ~ N(0, I) at each skill's start and evolves it within the skill as
    n = rho n + sqrt(1 - rho^2) n', and the residual acts with mean + std * n; 1 holds one draw
    over the whole skill, 0 is the per-step noise again. PPO's ratios stay those of the
    per-step Gaussian (as SB3's gSDE with ``sde_sample_freq``); a deviation from the paper.
    The PPO residual only (not ``rl.reskill_sac.residual_learner: sac``)."""


class SACParams(Section):
    """The flat SAC baseline (method ``sac``); RLlib's SAC on the new API stack."""

    actor_lr: PositiveFloat = 3e-4
    """SAC paper (Haarnoja et al. 2018) 3e-4 for all three; RLlib's default actor lr: 3e-5."""
    critic_lr: PositiveFloat = 3e-4
    alpha_lr: PositiveFloat = 3e-4
    gamma: UnitFloat = 0.99
    tau: PositiveFloat = 5e-3
    initial_alpha: PositiveFloat = 1.0
    batch_size: PositiveInt = 256
    hidden: list[PositiveInt] = Field(default=[256, 256], min_length=1)
    """ReLU MLPs of the policy and both Q-functions."""
    q_network: Literal["concat", "multi_stream"] = "concat"
    """The Q-functions' input: ``concat``, one MLP on [s, a] (the SAC paper's); ``multi_stream``,
    RLlib 2.60's default (s and a through their own MLPs, then a dense tanh fusion network
    [256, 256]: ~9x the multiply-adds, ~1.9x the trial time here, docs/learning.md 5l)."""
    buffer_size: PositiveInt = 1_000_000
    learning_starts: NonNegativeInt = 1_500
    """Env steps sampled before the first update (RLlib's default)."""
    updates_per_step: PositiveFloat = 0.05
    """SAC updates per env step (RLlib's ``training_intensity`` = batch_size x this). 1 is the
    SAC paper's; at ~10-16 env steps/s on 2 cores it would not fit the default budget."""
    rollout_fragment_length: PositiveInt = 25
    """Env steps per sub-env between two rounds of updates. RLlib's SAC default, 1, pays an
    iteration's fixed overhead every num_envs steps (the throughput cap, benchmarks/
    rl_throughput.py); the update-to-data ratio is set by updates_per_step either way."""


class ParrotParams(SACParams):
    """The PaRRot baseline (method ``parrot``): the flat SAC's settings, acting in the base space
    of the skill model's single-step action prior."""

    base_action_limit: PositiveFloat = 3.0
    """The agent's actions u are squashed to [-limit, limit] in the prior's N(0, I) base space
    (as ``rl.high_action_limit`` for a skill prior); PaRRot's paper does not bound them."""


class SkillSACParams(Section):
    """A SAC high level over a skill prior's base space, regularised towards the prior (methods
    ``spirl``; ``reskill_sac*`` extend it with a residual, ``pipeline.rl.sac_modules``)."""

    actor_lr: PositiveFloat = 3e-4
    """SAC paper 3e-4 (actor, critics and temperature); RLlib's default actor lr: 3e-5."""
    critic_lr: PositiveFloat = 3e-4
    alpha_lr: NonNegativeFloat = 3e-4
    """The learned temperature's lr; 0 keeps it at ``high_initial_alpha``: a fixed weight on the
    KL to the prior, ``target_divergence`` unused (with a SAC residual, its temperature too)."""
    gamma: UnitFloat = 0.99
    """Per RLlib step of a level: per decision for the high level (it sees the H rewards summed),
    per task step for the residual."""
    tau: PositiveFloat = 5e-3
    batch_size: PositiveInt = 256
    """Transitions per level per update."""
    hidden: list[PositiveInt] = Field(default=[256, 256], min_length=1)
    """ReLU MLPs of each level's policy and both Q-functions."""
    q_network: Literal["concat", "multi_stream"] = "concat"
    """Each SAC level's Q-functions: ``concat``, one MLP on [s, a] (the SAC paper's, SPiRL's
    critic); ``multi_stream``, RLlib 2.60's default (as ``rl.sac.q_network``; the setting of every
    ``reskill_sac`` and ``spirl`` run before session 16)."""
    buffer_size: PositiveInt = 1_000_000
    """RLlib env steps of the episodes whose SAC-level transitions the replay buffer keeps,
    oldest evicted first: H + 1 per decision with a residual (each task step and the decision),
    1 without. A bounded window against the residual's drift: 22,000 keeps the last ~20k task
    steps."""
    learning_starts: NonNegativeInt = 1_500
    """Task steps sampled before the first update (converted to RLlib env steps: without a
    residual an RLlib step is a whole skill, and 1,500 of them delayed learning to 15k task
    steps in a first version)."""
    updates_per_decision: PositiveFloat = 1.0
    """SAC updates per high-level decision (each update trains both levels on one batch each;
    RLlib's ``training_intensity`` = batch_size x this / (H + 1))."""
    target_divergence: PositiveFloat = 5.0
    """KL(pi_HL(g | s) || N(0, I)) the high level's learned temperature steers towards (nats;
    SPiRL's target divergence on its kitchen tasks: 5)."""
    high_initial_alpha: PositiveFloat = 0.1
    """Initial weight of the high level's KL term (SPiRL starts it at 1, ../shared/REFERENCE.md
    section 8; ``rl.spirl`` does, ``rl.reskill_sac`` starts at 0.1)."""


class ReSkillSACParams(SkillSACParams):
    """Off-policy ReSkill (method ``reskill_sac``): the high level trained by RLlib's SAC,
    regularised towards the skill prior (``pipeline.rl.sac_modules``); the residual by PPO beside
    it (``residual_learner: ppo``) or by the same SAC (``sac``). The ``residual_*`` settings
    below are the SAC residual's; a PPO residual takes ``rl.residual``'s."""

    residual_learner: Literal["ppo", "sac"] = "ppo"
    """How the residual trains. ``ppo``: ``reskill``'s residual (module and PPO settings
    ``rl.residual``) on each iteration's freshly sampled episodes, by a second learner group
    beside the SAC one (``pipeline.rl.algorithm.ReSkillSAC``); ``sac``: both levels SAC in one
    learner group, which wrecked the decoded skills on BlockCollect (docs/offpolicy.md)."""
    residual_target_entropy: float | None = None
    """The residual's SAC target entropy; null = RLlib's -action_dim."""
    residual_initial_alpha: PositiveFloat = 0.01
    """The residual's entropy weight at the start. RLlib's 1.0 made the entropy bonus (~3 per
    step) outweigh the sparse reward (<= 1 per step): the residual stayed at maximal noise and,
    as the gate opened, BlockCollect's training success fell from 0.25 to 0 (docs/offpolicy.md)."""
    residual_actor_from_weight: UnitFloat = 0.5
    """The residual's actor and temperature start learning once the gate w reaches this (its
    critics learn from the start: a critic burn-in, as residual policy learning); 0 = always."""
    residual_log_std_init: float = -2.5
    """The residual policy's initial pre-tanh log-std (std 0.08, as ``rl.residual``), mean ~0."""
    residual_fixed_std: bool = False
    """Keep the residual's std at ``residual_log_std_init`` (only its mean is learned): a learned
    std grew ~6x under the critic's gradient and wrecked the skills (docs/offpolicy.md)."""


class HACParams(Section):
    """HAC (Levy et al. 2019), two levels (method ``hac``, ``pipeline.rl.hac``): both levels SAC
    (RLlib has no DDPG on its new stack; HAC's paper uses DDPG), trained on relabelled
    transitions (``pipeline.rl.hac_replay``). HAC's own settings (../shared/REFERENCE.md) where
    this budget allows; the departures are listed in docs/baselines.md."""

    horizon: PositiveInt = 10
    """H: the low level's steps per subgoal at most (the issue's and the skills' H)."""
    subgoal_range: list[PositiveFloat] = Field(default=[0.3, 0.3, 0.25], min_length=3, max_length=3)
    """Half-range (x, y, z, m) of the subgoal box around the gripper's start position, for the
    gripper's and the object's part of a subgoal alike."""
    subgoal_threshold: PositiveFloat = 0.05
    """A subgoal is reached when the gripper and the object are each within this (m) of theirs."""
    subgoal_test_rate: UnitFloat = 0.3
    """Share of attempts that test their subgoal (the low level acts without noise; HAC: 0.3);
    evaluation episodes test none."""
    test_penalty: PositiveFloat = 10.0
    """A missed test subgoal's terminal reward is minus this (HAC: -H)."""
    her_goals: NonNegativeInt = 3
    """Hindsight goal copies per transition and level (HAC: 3, the attempt's last state among them)."""
    actor_lr: PositiveFloat = 1e-3
    """HAC: 1e-3 for actor and critic."""
    critic_lr: PositiveFloat = 1e-3
    alpha_lr: PositiveFloat = 3e-4
    initial_alpha: PositiveFloat = 0.1
    gamma: UnitFloat = 0.98
    """Per RLlib step of a level: per attempt (high), per task step (low); HAC: 0.98."""
    tau: PositiveFloat = 5e-3
    """Target networks' Polyak rate (HAC has none, its Q bounded by a sigmoid instead)."""
    batch_size: PositiveInt = 256
    """Transitions per level per update (HAC: 1024)."""
    hidden: list[PositiveInt] = Field(default=[64, 64, 64], min_length=1)
    """ReLU MLPs of each level's policy and Q-functions (HAC: 3 x 64)."""
    q_network: Literal["concat", "multi_stream"] = "concat"
    """Each level's Q-functions: ``concat``, one MLP on [s, a] (HAC's critic, the SAC paper's);
    ``multi_stream``, RLlib 2.60's default (as ``rl.sac.q_network``; the setting of every run
    before the seventeenth session)."""
    buffer_size: PositiveInt = 300_000
    """Transitions kept per level (relabelled copies included)."""
    learning_starts: NonNegativeInt = 1_000
    """RLlib env steps (low-level steps and high-level decisions) before the first update."""
    updates_per_step: PositiveFloat = 0.1
    """SAC updates (each trains both levels on one batch each) per RLlib env step (HAC: 40 per
    level after each episode, ~0.36 per step at 100-step episodes, params/paper.yaml). 0.25
    learned nothing on any task at 60k steps and cost ~2.4x the trial time of 0.1
    (docs/baselines.md), so the default scale takes 0.1 for the make run's budget."""


class GateParams(Section):
    """The residual gate w = 1 / (1 + exp(-growth (steps - centre))) over global task steps."""

    centre: NonNegativeFloat = 10_000
    """Paper 10k steps; reference code 18k (PyramidStack 45k)."""
    growth: PositiveFloat = 3e-4
    """Paper 3e-4; reference code 1e-3 (PyramidStack 1.25e-4)."""
    from_zero: bool = True
    """Rescale the logistic to start at exactly 0 (the paper's description); false = the raw
    logistic, 0.047 at step 0 with the paper's centre and growth (``pipeline.rl.gate``)."""


class RLTaskParams(Section):
    env: str
    """Gymnasium id of the downstream task."""
    skills: str
    """Data set whose skill model the agent uses (models/skills/<skills>/)."""
    methods: list[str] | None = None
    """Registered methods this task's sweep may train: it trains those of ``rl.methods`` that are
    listed here (null: all of ``rl.methods``)."""
    evaluate_on: dict[str, dict[str, Any]] = {}
    """Named extra evaluations of each trial's final policy, each a change to this task's own
    ``envs`` section for that evaluation only, e.g. ``{held_out: {object_set: held_out}}`` on
    ComplexHook: success on objects the agent never trained on, beside the usual evaluation
    in the training env. Same episodes and modes as the final evaluation."""
    env_steps_factor: PositiveFloat = 1.0
    """This task's trials train for ``rl.env_steps`` x this task steps (a factor rather than a
    count, so that every scale's budget applies to it in proportion)."""


class RLEvaluationParams(Section):
    episodes: PositiveInt = 100
    """Seeded episodes per evaluation, each run with the policies' means and sampled."""
    seed: NonNegativeInt = 1_000_000
    """Evaluation episodes use seeds seed .. seed + episodes - 1 (apart from training seeds)."""
    video: Literal["lowest_seed", "every_seed", "none"] = "lowest_seed"
    """Render the first episode of a trial's final evaluation to a GIF: for each method's lowest
    seed only (the GIF ``results/videos/<task>/<method>.gif`` publishes; rendering is in
    software without a GPU, ~7 s per 50-step episode), for every trial, or for none."""
    stochastic: Literal["final", "every"] = "final"
    """When the episodes are also run with sampled actions: at the trial's final evaluation
    only (the report's stochastic rate), or at every one (a stochastic curve, at ~1.5x the
    evaluation time). Evaluation is about a third of a ReSkill trial's wall time at the default
    scale (each evaluation's own time is recorded as ``eval_s``)."""
    variants_stochastic: bool = False
    """Whether the ``rl.tasks.<task>.evaluate_on`` variants (ComplexHook's held-out objects) also
    run their episodes with sampled actions. Off by default: the held-out objects' stochastic
    rate cost ~2 min of the default ``make run`` and the report's generalisation table leads
    with the deterministic one; the training env's final evaluation always has both."""
    drift_states: NonNegativeInt = 20
    """Start states from which each evaluation of a method with a residual measures how far
    the residual moves the first skill's end positions (``pipeline.rl.drift``); 0 = not
    measured."""
    batch_envs: PositiveInt = 10
    """Episodes an evaluation steps side by side, in as many envs: each level acts for all of
    them in one forward pass (``pipeline.rl.evaluate.run_batched``); 1 = one at a time. A
    batch's actions match one-at-a-time ones to float rounding (~1e-7)."""


class RLParams(Section):
    tasks: dict[str, RLTaskParams] = {
        "block_collect": RLTaskParams(env="ReSkill/BlockCollect-v0", skills="block",
                                      methods=["reskill", "reskill_no_residual"]),
        "slippery_push": RLTaskParams(env="ReSkill/SlipperyPush-v0", skills="block"),
        "table_cleanup": RLTaskParams(env="ReSkill/TableCleanup-v0", skills="block"),
        "pyramid_stack": RLTaskParams(env="ReSkill/PyramidStack-v0", skills="block"),
        "complex_hook": RLTaskParams(env="ReSkill/ComplexHook-v0", skills="hook",
                                     evaluate_on={"held_out": {"object_set": "held_out"}}),
    }
    """The RL tasks; ``rl@<name>`` in dvc.yaml runs one sweep per task. ``block_collect`` is the
    sanity check: the skills' own collection env, where the agent must match the controllers."""
    methods: list[str] = Field(
        default=["reskill", "reskill_no_prior", "reskill_no_residual", "reskill_sac", "spirl",
                 "parrot", "hac", "ppo", "sac", "bc_finetune"],
        min_length=1,
    )
    """Names of registered methods (``pipeline.rl.methods``: ``reskill``, ``reskill_no_prior``,
    ``reskill_no_residual``, ``ppo``, and any ``register``-ed); each (method, seed) is a trial."""
    seeds: list[NonNegativeInt] = Field(default=[0, 1, 2], min_length=1)
    method_seeds: dict[str, list[NonNegativeInt]] = {
        "ppo": [0], "sac": [0], "bc_finetune": [0], "reskill_no_prior": [0], "reskill_sac": [0],
        "spirl": [0], "parrot": [0], "hac": [0]}
    """Seeds of a method instead of ``seeds`` (e.g. ``{sac: [0]}`` for a baseline too slow for
    every seed at this scale); the report gives each method's number of seeds."""
    env_steps: PositiveInt = 60_000
    """Task env steps per trial (the reference: ~24M)."""
    task_steps_per_iteration: PositiveInt = 2_000
    """Task env steps sampled per PPO iteration, whatever the method (RLlib counts a high-level
    decision as an env step too; ``pipeline.rl.algorithm`` converts)."""
    num_env_runners: NonNegativeInt = 0
    """0 = sample in the trial's own process (fastest on 2 cores, STACK.md)."""
    num_envs_per_env_runner: PositiveInt = 8
    """Envs each env runner steps together, one batched forward pass for all of them: RLlib's
    per-step overhead is shared: 4 gave 1.3-1.6x the task steps/s of one env
    (``benchmarks/rl_throughput.py``), 8 another 1.15x for ``reskill`` and ``ppo`` trials
    (docs/learning.md 5m)."""
    torch_threads: PositiveInt | None = 1
    """torch intra-op threads in each trial's process (null: torch's default, all cores). Two
    trials run side by side on 2 cores; with torch's default each would start 2 threads that
    fight for them (as measured for the skill model, ``benchmarks/skills_throughput.py``), and
    the same seed did not always give the same curve across runs."""
    normalize_observations: bool = True
    """Both levels (policies and critics) see the task state as (s - mean) / std with the skill
    model's statistics of the collection data: Fetch scales velocities by dt (~1e-3), so raw
    inputs hide exactly what a policy needs to stop a sliding block. Reference code: raw."""
    time_aware: bool = True
    """Append the share of the episode left, 1 - t / T, to both levels' inputs (every method's).
    Episodes end only at the time limit, and success is judged at its last step; without the
    time a policy cannot tell a state with 5 steps left from one with 50, nor a critic value it
    (Pardo et al. 2018). Paper and reference: no (``params/paper.yaml``); measured on BlockCollect's
    no-residual rung, 0.77 -> 0.83 (docs/learning.md 5j)."""
    time_limit: Literal["bootstrap", "terminal"] = "bootstrap"
    """What the episode's time limit is to every method's learner. ``bootstrap`` (paper,
    reference code: SpinningUp bootstraps at a timeout): a truncation, valued with V(s_T) as if
    the episode went on. ``terminal``: the end of the task (no value after it), which Pardo et
    al. 2018 prescribe when the time left is an input; needs ``time_aware: true``. With SAC's
    high level the bootstrapped limit values a state at the goal as ~1/(1 - gamma) more
    decisions of reward (docs/offpolicy.md)."""
    high_action_limit: PositiveFloat = 3.0
    """High-level actions are clipped to [-limit, limit] (in the flow's N(0, I) base space)."""
    high_mean_space: Literal["base", "latent"] = "base"
    """Where the high level's policy mean is computed (``reskill``, ``reskill_no_residual``).
    ``base`` (paper, reference code): a Gaussian over g whose mean network outputs g.
    ``latent``: the mean network outputs a skill z and the frozen prior maps it to the mean
    f(z, s) in g; the noise (exploration) stays in g (``pipeline.rl.modules``)."""
    checkpoint_every: PositiveInt = 15
    """Training iterations between checkpoints (each one is evaluated)."""
    evaluation: RLEvaluationParams = RLEvaluationParams()
    gate: GateParams = GateParams()
    high: PPOLevelParams = PPOLevelParams(lr=1e-3, minibatch_size=64, num_epochs=30)
    """The high level's PPO (methods ``reskill*``)."""

    def env_steps_of(self, task: str) -> int:
        """Task env steps per trial of ``task``: ``env_steps`` x its ``env_steps_factor``."""
        return max(1, round(self.env_steps * self.tasks[task].env_steps_factor))

    def methods_of(self, task: str) -> list[str]:
        """The methods ``task``'s sweep trains, in ``methods``' order: those also in
        ``tasks[task].methods`` (all where that is null)."""
        chosen = self.tasks[task].methods
        return [m for m in self.methods if chosen is None or m in chosen]

    def seeds_of(self, method: str) -> list[int]:
        """The seeds ``method`` runs with: ``method_seeds[method]``, else ``seeds``."""
        return list(self.method_seeds.get(method, self.seeds))
    residual: ResidualPPOParams = ResidualPPOParams(log_std_init=-2.5, mean_init_scale=0.01)
    """The residual's PPO (``reskill``, ``reskill_no_prior``)."""
    sac: SACParams = SACParams()
    """The flat SAC baseline (method ``sac``)."""
    reskill_sac: ReSkillSACParams = ReSkillSACParams()
    """Off-policy ReSkill (method ``reskill_sac``)."""
    parrot: ParrotParams = ParrotParams()
    """The PaRRot baseline (method ``parrot``): flat SAC through a behaviour prior over actions."""
    spirl: SkillSACParams = SkillSACParams(high_initial_alpha=1.0)
    """The SPiRL baseline (method ``spirl``): SAC over SPiRL's Gaussian skill prior, KL-regularised
    towards it, decoded skills as they are (no residual)."""
    hac: HACParams = HACParams()
    """The HAC baseline (method ``hac``): two goal-conditioned SAC levels, subgoals in the
    gripper / object position space, hindsight actions, goals and subgoal tests."""
    bc_finetune: PPOLevelParams = PPOLevelParams(log_std_init=-1.0)
    """PPO of the ``bc_finetune`` baseline (its hidden sizes are ``bc.hidden``'s); log-std -1
    (std 0.37): exploration around the cloned policy rather than from scratch."""
    ppo: PPOLevelParams = PPOLevelParams(log_std_init=-0.5)
    """The flat PPO baseline (method ``ppo``): SpinningUp's settings, log-std -0.5 as the
    reference code's Gaussian policies."""


# ---------------------------------------------------------------------------------------------
# report: figures and tables from finished runs (pipeline/report)
# ---------------------------------------------------------------------------------------------


class ExplorationParams(Section):
    """The paper's exploration evidence from the agents' own untrained policies (dvc stage
    ``exploration``, ``pipeline.rl.exploration``): Table 1 and Figure 6."""

    strategies: dict[str, str] = {"skill_prior": "reskill", "skill_space": "reskill_no_prior",
                                  "behaviour_prior": "parrot", "gaussian": "sac"}
    """Table 1's four strategies, each the method whose untrained policy explores as it does in
    training: the skill prior is ``reskill``'s high level through the flow (its residual's gate
    starts shut), skill space a high level over z (``reskill_no_prior``), the behaviour prior
    PaRRot's flow over actions (``parrot``), Gaussian a flat policy (``sac``)."""
    tasks: list[str] = Field(default=["slippery_push", "table_cleanup", "pyramid_stack",
                                      "complex_hook"], min_length=1)
    """``rl.tasks`` names the steps are spread over (evenly); the paper's Table 1: its four."""
    steps: PositiveInt = 20_000
    """Task steps per strategy, over all ``tasks`` (the paper: the first 20k steps of training)."""
    seed: NonNegativeInt = 0
    """Seeds the untrained networks and the episodes (seed, seed + 1, ...: the same start states
    for every strategy)."""
    figure_task: str = "slippery_push"
    """The task whose start states Figure 6 (``reports/exploration.png``) draws."""
    figure_episodes: PositiveInt = 4
    """Start states (the first episodes of every strategy on ``figure_task``) in Figure 6."""
    workers: PositiveInt = 2
    """Processes the (strategy, task) jobs run in (1 = in the stage's own process)."""


class ReportParams(Section):
    baseline_episodes: PositiveInt = 200
    """Seeded episodes of each task's matching scripted controller (the paper's baseline)."""
    baseline_seed: NonNegativeInt = 0
    baseline_workers: PositiveInt = 2
    """Processes the scripted baselines run in (one env each; 1 = in the report's own)."""
    efficiency_pairs: list[Annotated[tuple[str, str], Field(strict=False)]] = [
        ("reskill_sac", "reskill")]
    """[method, against] pairs the report compares at matched success
    (``pipeline.report.efficiency``): task steps and wall time to the success both reach."""
    efficiency_min_success: UnitFloat = 0.1
    """Below this matched success (the lower of the pair's final rates) no ratio is given:
    a few lucky episodes are no level to compare the steps to."""


# ---------------------------------------------------------------------------------------------
# the whole file
# ---------------------------------------------------------------------------------------------


class Params(Section):
    scale: Literal["default", "smoke", "paper"] = "default"
    run: RunParams = RunParams()
    envs: EnvsParams = EnvsParams()
    noise: NoiseParams = NoiseParams()
    collect: CollectParams = CollectParams()
    skills: SkillsParams = SkillsParams()
    bc: BCParams = BCParams()
    rl: RLParams = RLParams()
    exploration: ExplorationParams = ExplorationParams()
    report: ReportParams = ReportParams()

    @model_validator(mode="after")
    def _names_refer_to_things_that_exist(self) -> "Params":
        """Mappings keyed by names (controllers, data sets, methods) only take known names."""
        from pipeline.controllers import CONTROLLERS
        from pipeline.rl.methods import METHODS

        datasets = set(self.collect.datasets)
        problems: list[tuple[str, Any, str]] = []
        for name, dataset in self.collect.datasets.items():
            for controller in dataset.controllers:
                if controller not in CONTROLLERS:
                    problems.append((f"collect.datasets.{name}.controllers.{controller}",
                                     dataset.controllers[controller],
                                     f"unknown controller; allowed: {', '.join(CONTROLLERS)}"))
        for field in ("envs", "objects"):
            for name, value in getattr(self.skills.exploration, field).items():
                if name not in datasets:
                    problems.append((f"skills.exploration.{field}.{name}", value,
                                     f"unknown data set; allowed: {', '.join(sorted(datasets))}"))
        import pipeline.envs

        for task, spec in self.rl.tasks.items():
            for variant, changes in spec.evaluate_on.items():
                try:
                    pipeline.envs.with_task_params(self.envs, spec.env, changes)
                except ValidationError as err:  # named as the key inside evaluate_on
                    for error in err.errors():
                        inside = ".".join(str(part) for part in error["loc"][1:])
                        problems.append((f"rl.tasks.{task}.evaluate_on.{variant}.{inside}",
                                         error.get("input"), f"{error['msg']} (as an env "
                                         f"param of {spec.env})"))
                except ValueError as err:
                    problems.append((f"rl.tasks.{task}.evaluate_on.{variant}", changes, str(err)))
            if spec.skills not in datasets:
                problems.append((f"rl.tasks.{task}.skills", spec.skills,
                                 f"unknown data set; allowed: {', '.join(sorted(datasets))}"))
        targets = set(self.skills.action_target)
        if targets != set(datasets):
            problems.append(("skills.action_target", self.skills.action_target,
                             f"needs one entry per data set: {', '.join(sorted(datasets))}"))
        if self.skills.action_prior_steps_per_window > self.skills.horizon:
            problems.append(("skills.action_prior_steps_per_window",
                             self.skills.action_prior_steps_per_window,
                             f"must not exceed skills.horizon ({self.skills.horizon}): a window "
                             "holds that many steps"))
        if self.skills.horizon > self.collect.horizon:
            problems.append(("skills.horizon", self.skills.horizon,
                             f"must not exceed collect.horizon ({self.collect.horizon}): only "
                             "trajectories longer than collect.horizon are kept, and every one "
                             "must hold a whole skill window"))
        for method in self.rl.methods:
            if method not in METHODS:
                problems.append(("rl.methods", method,
                                 f"unknown method; allowed: {', '.join(METHODS)}"))
        if self.rl.time_limit == "terminal" and not self.rl.time_aware:
            problems.append(("rl.time_limit", self.rl.time_limit,
                             "terminal needs rl.time_aware: true (with the time left in the "
                             "inputs the time limit is part of the task; without it no state "
                             "tells that the episode ends: use bootstrap)"))
        if (self.rl.residual.noise_correlation is not None
                and self.rl.reskill_sac.residual_learner == "sac"
                and "reskill_sac" in {*self.rl.methods, *(m for t in self.rl.tasks.values()
                                                          for m in t.methods or [])}):
            problems.append(("rl.residual.noise_correlation", self.rl.residual.noise_correlation,
                             "applies to the PPO residual only; with rl.reskill_sac."
                             "residual_learner: sac set it to null or drop reskill_sac from "
                             "rl.methods"))
        if list(self.rl.bc_finetune.hidden) != list(self.bc.hidden):
            problems.append(("rl.bc_finetune.hidden", self.rl.bc_finetune.hidden,
                             f"must equal bc.hidden ({self.bc.hidden}): PPO fine-tunes the BC "
                             "policy"))
        for task, spec in self.rl.tasks.items():
            for method in spec.methods or []:
                if method not in METHODS:
                    problems.append((f"rl.tasks.{task}.methods", method,
                                     f"unknown method; allowed: {', '.join(METHODS)}"))
        for method, seeds in self.rl.method_seeds.items():
            if method not in self.rl.methods:
                problems.append((f"rl.method_seeds.{method}", seeds,
                                 f"not in rl.methods ({', '.join(self.rl.methods)})"))
            elif not seeds:
                problems.append((f"rl.method_seeds.{method}", seeds, "needs at least one seed"))
        for strategy, method in self.exploration.strategies.items():
            if method not in METHODS:
                problems.append((f"exploration.strategies.{strategy}", method,
                                 f"unknown method; allowed: {', '.join(METHODS)}"))
        for task in self.exploration.tasks:
            if task not in self.rl.tasks:
                problems.append(("exploration.tasks", task,
                                 f"unknown task; allowed: {', '.join(self.rl.tasks)}"))
        if self.exploration.figure_task not in self.exploration.tasks:
            problems.append(("exploration.figure_task", self.exploration.figure_task,
                             f"not in exploration.tasks ({', '.join(self.exploration.tasks)})"))
        for pair in self.report.efficiency_pairs:
            for method in pair:
                if method not in METHODS:
                    problems.append(("report.efficiency_pairs", list(pair),
                                     f"unknown method {method!r}; allowed: {', '.join(METHODS)}"))
            if pair[0] == pair[1]:
                problems.append(("report.efficiency_pairs", list(pair),
                                 "compares a method with itself; name two methods"))
        if problems:
            # one problem per line: the messages themselves contain "; allowed: ..."
            raise ValueError("\n".join(f"{k} = {v!r}: {why}" for k, v, why in problems))
        return self


class ParamsError(ValueError):
    """A parameter file is unreadable, has an unknown key, or a value out of range."""


def load_params(path: str | Path = DEFAULT_PARAMS, scale: str | None = None) -> Params:
    """Read ``path``, merge the overlay of its (or the given) scale, validate, return it typed."""
    path = Path(path)
    base = _read_yaml(path)
    scale = scale if scale is not None else base.get("scale", "default")
    if scale not in SCALES:
        raise ParamsError(f"{path}: scale = {scale!r}: allowed values are {', '.join(SCALES)}")
    overlay_path = path.parent / "params" / f"{scale}.yaml"
    merged = _merge(dict(base, scale=scale), _read_yaml(overlay_path), overlay_path, ())
    source = str(path) if scale == "default" else f"{path} + params/{scale}.yaml"
    return validate_params(merged, source)


def validate_params(data: dict[str, Any], source: str = "params") -> Params:
    """Validate an already merged parameter tree; ``source`` names it in the error message."""
    try:
        return Params.model_validate(data)
    except ValidationError as err:
        raise ParamsError(_describe(err, source)) from None


def load_or_exit(path: str | Path = DEFAULT_PARAMS) -> Params:
    """For stages: the validated parameters, or a one-paragraph error and exit status 2."""
    try:
        return load_params(path)
    except ParamsError as err:
        print(f"error: bad parameters\n{err}", file=sys.stderr)
        raise SystemExit(2) from None


def _read_yaml(path: Path) -> dict[str, Any]:
    try:
        data = yaml.safe_load(path.read_text())
    except FileNotFoundError:
        raise ParamsError(f"parameter file {path} does not exist") from None
    except yaml.YAMLError as err:
        raise ParamsError(f"{path} is not valid YAML: {err}") from None
    if data is None:
        return {}
    if not isinstance(data, dict):
        raise ParamsError(f"{path}: the top level must be a mapping, got {type(data).__name__}")
    return data


def _merge(base: dict, overlay: dict, overlay_path: Path, where: tuple) -> dict:
    """Deep-merge ``overlay`` into ``base``; an overlay may not invent keys."""
    merged = dict(base)
    for key, value in overlay.items():
        here = ".".join(map(str, (*where, key)))
        if key not in base:
            known = ", ".join(sorted(map(str, base))) or "(none)"
            raise ParamsError(
                f"{overlay_path}: unknown key {here!r}: an overlay may only change keys that "
                f"params.yaml has; known here: {known}"
            )
        if isinstance(value, dict) and isinstance(base[key], dict):
            merged[key] = _merge(base[key], value, overlay_path, (*where, key))
        else:
            merged[key] = value
    return merged


def _describe(err: ValidationError, source: str) -> str:
    lines = []
    for e in err.errors():
        key = ".".join(str(part) for part in e["loc"]) or "(top level)"
        if e["type"] == "value_error" and not e["loc"]:
            lines.extend(f"  {part}" for part in str(e["ctx"]["error"]).splitlines())
            continue
        if e["type"] == "extra_forbidden":
            lines.append(f"  {key} = {e['input']!r}: unknown key ({_allowed_keys(e['loc'])})")
        else:
            lines.append(f"  {key} = {e['input']!r}: {e['msg']}")
    return f"{source}: {len(lines)} invalid parameter(s)\n" + "\n".join(lines)


def _allowed_keys(loc: tuple) -> str:
    """The keys allowed beside an unknown one, found by walking the model along ``loc``."""
    model: Any = Params
    for part in loc[:-1]:
        field = getattr(model, "model_fields", {}).get(part)
        if field is None:
            # inside a dict of sections (e.g. per-env parameters): the value type is the model
            args = getattr(model, "__args__", ())
            model = args[-1] if args else None
            if model is None:
                return "see params.yaml"
            continue
        model = field.annotation
        args = [a for a in getattr(model, "__args__", ()) if isinstance(a, type)]
        if not (isinstance(model, type) and issubclass(model, BaseModel)) and args:
            model = args[-1]
    fields = getattr(model, "model_fields", None)
    return "allowed: " + ", ".join(fields) if fields else "see params.yaml"


def set_scale(scale: str, path: str | Path = DEFAULT_PARAMS) -> None:
    """Rewrite the ``scale:`` line of ``path`` in place (comments kept), after validating."""
    path = Path(path)
    load_params(path, scale=scale)  # refuse a scale whose merged parameters are invalid
    text = path.read_text()
    new, count = re.subn(r"(?m)^scale:.*$", f"scale: {scale}", text, count=1)
    if count == 0:
        new = f"scale: {scale}\n" + text
    if new != text:
        tmp = path.with_suffix(".yaml.tmp")
        tmp.write_text(new)
        tmp.replace(path)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(
        prog="python -m pipeline.config", description="Check or switch the pipeline's parameters."
    )
    sub = parser.add_subparsers(dest="command", required=True)
    check = sub.add_parser("check", help="validate params.yaml (+ its scale overlay), print them")
    check.add_argument("--params", default=str(DEFAULT_PARAMS))
    switch = sub.add_parser("set-scale", help="set the scale that params.yaml selects")
    switch.add_argument("scale", choices=SCALES)
    switch.add_argument("--params", default=str(DEFAULT_PARAMS))
    args = parser.parse_args(argv)
    try:
        if args.command == "check":
            print(yaml.safe_dump(load_params(args.params).model_dump(), sort_keys=False), end="")
        else:
            set_scale(args.scale, args.params)
            print(f"{args.params}: scale = {args.scale}")
    except ParamsError as err:
        print(f"error: bad parameters\n{err}", file=sys.stderr)
        raise SystemExit(2) from None


if __name__ == "__main__":
    main()
