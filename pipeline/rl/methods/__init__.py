"""The methods a sweep compares, by name: plugins (``pipeline.rl.methods.base.Method``).

Built in: ``reskill``, ``reskill_no_prior``, ``reskill_no_residual`` (``.reskill``) and the flat
baselines ``ppo`` (``.ppo``), ``sac`` (``.sac``) and ``bc_finetune`` (``.bc_finetune``); off-policy ReSkill ``reskill_sac``
(``.reskill_sac``); the SPiRL, PaRRot and HAC baselines ``spirl`` (``.spirl``), ``parrot`` (``.parrot``) and ``hac`` (``.hac``). Another method is a ``Method`` subclass ``register``-ed before the
params are loaded (README, "Adding a method").
"""

from pipeline.rl.methods.base import METHODS, Method, get_method, register, unregister
# The built-ins register themselves on import, in this order (the order of error messages).
from pipeline.rl.methods import reskill as _reskill  # noqa: E402, F401, I001
from pipeline.rl.methods import ppo as _ppo  # noqa: E402, F401
from pipeline.rl.methods import sac as _sac  # noqa: E402, F401
from pipeline.rl.methods import bc_finetune as _bc_finetune  # noqa: E402, F401
from pipeline.rl.methods import reskill_sac as _reskill_sac  # noqa: E402, F401
from pipeline.rl.methods import spirl as _spirl  # noqa: E402, F401
from pipeline.rl.methods import parrot as _parrot  # noqa: E402, F401
from pipeline.rl.methods import hac as _hac  # noqa: E402, F401

__all__ = ["METHODS", "Method", "get_method", "register", "unregister"]
