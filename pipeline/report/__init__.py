"""Figures and tables from finished runs (the ``report`` stage)."""
