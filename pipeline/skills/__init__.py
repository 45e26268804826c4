"""Skill model: VAE skill embedding + conditional real NVP skill prior (see model.py)."""

from pipeline.skills.flow import ConditionalRealNVP
from pipeline.skills.model import MODEL_FILE, SkillModel
from pipeline.skills.vae import SkillVAE

__all__ = ["MODEL_FILE", "ConditionalRealNVP", "SkillModel", "SkillVAE"]
