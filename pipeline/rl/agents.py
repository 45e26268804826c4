"""The agent (and module) ids of the multi-agent envs, in one place: the hierarchies' levels and
the flat methods' single module. Both the envs and everything that reads their modules
(evaluation, export, callbacks) import them from here."""

HIGH = "high"
"""The high level: picks a skill every H task steps (ReSkill's hierarchy, HAC's subgoals)."""
RESIDUAL = "residual"
"""ReSkill's residual policy: corrects each decoded action."""
LOW = "low"
"""HAC's low level: acts on the task to reach the high level's subgoal."""
SINGLE_AGENT = "default_policy"
"""RLlib's module id of a single-agent (flat) method."""


def agent_is_module(agent_id, episode, **kwargs):
    """Policy mapping of the multi-agent methods: each agent (``high``, ``residual``, ``low``) is
    its own module."""
    return agent_id
