"""Skill model: VAE skill embedding + conditional real NVP skill prior (``model.py``), their
training (``train.py``, ``stage.py``) and parameters (``params.py``).

Nothing is imported here, so that ``pipeline.config`` reads ``pipeline.skills.params`` without
torch: import the modules themselves (``from pipeline.skills.model import SkillModel``).
"""
