"""``spirl``: the SPiRL baseline (Pertsch et al. 2020), the paper's skill-prior comparison.

SPiRL's agent is a SAC high level that picks a skill z every H steps, regularised by
KL(pi(z | s) || p(z | s)) towards a state-conditioned Gaussian skill prior, with a learned
temperature steering that KL to a target divergence; the decoder executes the skill and nothing
corrects it. Here the skill model is the task's own (the same VAE and data as ``reskill``), and its
Gaussian prior is trained next to the flow in the skills stage (``pipeline.skills.gaussian_prior``,
SPiRL's objective: KL(q(z | s, a) || p(z | s)) with the posterior detached).

The agent is ``reskill_sac_no_residual`` with that Gaussian as the bijection: the policy acts on
g, the env executes z = mu(s) + sigma(s) g, and the KL of the policy over g to N(0, I) is exactly
its KL over z to p(z | s) (``pipeline.rl.modules.sac``). Its params: ``rl.spirl``, SPiRL's
settings where they fit this budget; where it departs from SPiRL's code (its tanh bound of 2 on z,
a Monte Carlo KL, a policy initialised from the prior, a 5 x 256 critic, a 50k-step warm-up,
time-outs as terminal) is listed in docs/baselines.md.
"""

from __future__ import annotations

from pipeline.rl.methods.base import register
from pipeline.rl.methods.reskill_sac import ReSkillSACMethod, SkillSACParams

SPIRL = register(ReSkillSACMethod(
    "spirl", uses_prior=True, uses_residual=False,
    summary="SPiRL: SAC over a Gaussian skill prior (KL-regularised), decoded skills as they are",
    section="spirl", prior="gaussian",
    # SPiRL starts the KL weight at 1 (../shared/REFERENCE.md section 8)
    section_default=SkillSACParams(high_initial_alpha=1.0),
    relative_cost=3.5))
