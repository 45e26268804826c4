"""Evaluation of trained modules: seeded episodes (``evaluate``), how far the residual moves a
skill (``drift``), the exported policy (``export``), replay of an exported policy (``rollout``)
and the results file with its intervals (``results``)."""
