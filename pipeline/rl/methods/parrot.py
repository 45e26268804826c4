"""``parrot``: the PaRRot baseline (Singh et al. 2021), the paper's single-step behaviour prior.

PaRRot learns a state-conditioned real NVP over single actions from the demonstrations and
trains its agent in that flow's base space: the agent's action u becomes a = f^-1(u, s), so even
a random policy acts like the data. Here the flow is trained in the skills stage on every
(s_t, a_t) of the same windows as the skill model (``skills.action_prior_hidden``; the file's
``action_prior``), and the agent is the flat SAC baseline (PaRRot's RL algorithm) on
``FlatTaskEnv`` with ``BehaviourPriorActions``: one action per task step, sparse reward.

PaRRot has no official code and the ReSkill paper gives no RL settings for it (../shared/REFERENCE.md
section 8), so these are ours: the flat SAC's (``rl.parrot`` = ``rl.sac``'s settings) with u
squashed to +-``rl.parrot.base_action_limit`` by SAC's tanh; the prior is conditioned on the
state vector, as every method's inputs here (PaRRot's paper: images).
"""

from __future__ import annotations

from typing import Any

from pipeline.rl.methods.base import register
from pipeline.rl.methods.sac import FlatSAC, SACParams
from pipeline.sections import PositiveFloat


class ParrotParams(SACParams):
    """The PaRRot baseline (method ``parrot``): the flat SAC's settings, acting in the base space
    of the skill model's single-step action prior."""

    base_action_limit: PositiveFloat = 3.0
    """The agent's actions u are squashed to [-limit, limit] in the prior's N(0, I) base space
    (as ``rl.high_action_limit`` for a skill prior); PaRRot's paper does not bound them."""


class Parrot(FlatSAC):
    name = "parrot"
    summary = "PaRRot: flat SAC in the base space of a single-step behaviour prior"
    owned_sections = ("parrot",)
    sections = {"parrot": ParrotParams()}
    normalize_actions = True  # RLlib maps SAC's [-1, 1] onto +-base_action_limit
    relative_cost = 2.8

    def section(self, params):
        return params.rl.parrot

    def env_config(self, trial) -> dict[str, Any]:
        return {**super().env_config(trial),
                "action_prior": {"skills": trial.skills.data,
                                 "limit": trial.rl.parrot.base_action_limit}}


PARROT = register(Parrot())
