"""``spirl``: the SPiRL baseline (Pertsch et al. 2020), the paper's skill-prior comparison.

SPiRL's agent is a SAC high level that picks a skill z every H steps, regularised by
KL(pi(z | s) || p(z | s)) towards a state-conditioned Gaussian skill prior, with a learned
temperature steering that KL to a target divergence; the decoder executes the skill and nothing
corrects it. Here the skill model is the task's own (the same VAE and data as ``reskill``), and its
Gaussian prior is trained next to the flow in the skills stage (``pipeline.skills.gaussian_prior``,
SPiRL's objective: KL(q(z | s, a) || p(z | s)) with the posterior detached).

The agent is ``reskill_sac_no_residual`` with that Gaussian as the bijection: the policy acts on
g, the env executes z = mu(s) + sigma(s) g, and the KL of the policy over g to N(0, I) is exactly
its KL over z to p(z | s) (``pipeline.rl.sac_modules``). Where it differs from SPiRL's code: the
policy over g is tanh-squashed to +-``rl.high_action_limit`` (SPiRL's Gaussian over z is not
squashed), and SPiRL starts its policy from the prior's weights, which through the bijection is
N(0, I) in g, where RLlib's initialisation gives a mean near 0 and a std near 1 before the squash.
Its params: ``rl.spirl``.
"""

from __future__ import annotations

from pipeline.rl.methods.base import register
from pipeline.rl.methods.reskill_sac import ReSkillSACMethod

SPIRL = register(ReSkillSACMethod(
    "spirl", uses_prior=True, uses_residual=False,
    summary="SPiRL: SAC over a Gaussian skill prior (KL-regularised), decoded skills as they are",
    section="spirl", prior="gaussian"))
