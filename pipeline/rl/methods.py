"""The methods a sweep compares, by name. Adding a method is one entry in ``METHODS``.

A method says how the hierarchy is wired; everything else (PPO settings, budgets) is shared:

- ``reskill``: the high level acts in the flow's base space (g ~ pi_HL(g | s), z = f^-1(g, s));
  the residual corrects each decoded action, gated in by w.
- ``reskill_no_prior``: the high level outputs the skill z directly (the paper's "no skill prior"
  ablation); residual as in ``reskill``.
- ``reskill_no_residual``: skills from the prior as in ``reskill``, executed as decoded.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Method:
    name: str
    uses_prior: bool
    """High-level actions are mapped through the skill prior's inverse (else they are z)."""
    uses_residual: bool
    """A residual PPO agent corrects every decoded action."""
    summary: str


METHODS: dict[str, Method] = {
    m.name: m
    for m in (
        Method("reskill", True, True, "skill prior + residual (the paper's method)"),
        Method("reskill_no_prior", False, True, "high level outputs z directly; residual"),
        Method("reskill_no_residual", True, False, "skill prior, decoded actions as they are"),
    )
}


def get_method(name: str) -> Method:
    try:
        return METHODS[name]
    except KeyError:
        raise ValueError(f"unknown method {name!r}; allowed: {', '.join(METHODS)}") from None
