"""RLlib's PPO for every PPO trial, and the pieces every PPO level is built from: its RLModule
spec, its learner settings and its loss settings (``rl.high``, ``rl.residual``, ``rl.ppo``, ...,
all ``PPOLevelParams``). The methods assemble them into their configs
(``pipeline.rl.methods.reskill.build_ppo_config``, ``pipeline.rl.methods.ppo.build_flat_ppo_config``).

``ReSkillPPO`` overrides RLlib's private ``Algorithm._setup_logdir`` (Ray 2.60): an Algorithm
built outside Tune's trainable wrapper has no public setting for its log dir, which RLlib puts
under ``~/ray_results``, and removes it when the algorithm stops. ``tests/test_rl_methods.py``
checks that it lands in the temp dir and is gone after ``stop()``.
"""

from __future__ import annotations

import math
import shutil
import tempfile
from pathlib import Path
from typing import Any

from ray.rllib.algorithms.ppo import PPO
from ray.rllib.core.rl_module.rl_module import RLModuleSpec

from pipeline.rl.learners.ppo import KL_EARLY_STOP, MINIBATCH_SIZE, NUM_EPOCHS, VALUE_LR
from pipeline.rl.modules.ppo import GaussianPolicyModule, LatentMeanPolicyModule
from pipeline.rl.rllib_overrides import check_rllib

check_rllib()  # this module overrides private RLlib methods: fail on an unchecked Ray

TEMP_LOGDIR_PREFIX = "reskill-rllib-"
"""The log dirs ``ReSkillPPO`` and ``ReSkillSAC`` make in the system temp dir (and remove)."""


class ReSkillPPO(PPO):
    """RLlib's PPO, with its log dir in the system temp dir when no Tune storage is given.

    An Algorithm built outside Tune's own trainable wrapper (as in our Tune function trials and
    in tests) otherwise creates a dir under a hard-coded ``~/ray_results``
    (``ray.train.constants.DEFAULT_STORAGE_PATH``); we write nothing outside the repo and temp.
    """

    def _setup_logdir(self):
        if self._storage:
            return super()._setup_logdir()
        self._logdir = tempfile.mkdtemp(prefix=TEMP_LOGDIR_PREFIX)

    def cleanup(self) -> None:
        super().cleanup()
        remove_temp_logdir(self)


def remove_temp_logdir(algo) -> None:
    """Remove the temp log dir ``_setup_logdir`` made (nothing writes into it outside Tune); a
    log dir under Tune's storage stays."""
    logdir = Path(getattr(algo, "_logdir", "") or "")
    if logdir.name.startswith(TEMP_LOGDIR_PREFIX) and logdir.parent == Path(tempfile.gettempdir()):
        shutil.rmtree(logdir, ignore_errors=True)


def module_spec(level, init_policy: dict | None = None, prior: dict | None = None) -> RLModuleSpec:
    """The RLModule of one level (``rl.high``, ``rl.residual``, a flat method's section);
    ``init_policy``: weights of its mean network to start from; ``prior``: the high level's mean
    lives in the skill space and goes through this prior (``LatentMeanPolicyModule``). The
    residual's (``ResidualPPOParams``) takes its noise from the env when it is correlated."""
    held_noise = getattr(level, "noise_correlation", None) is not None
    return RLModuleSpec(
        module_class=GaussianPolicyModule if prior is None else LatentMeanPolicyModule,
        model_config={
            "hidden": list(level.hidden),
            "log_std_init": level.log_std_init,
            "mean_init_scale": level.mean_init_scale,
            "init_policy": init_policy,
            **({"held_noise": True} if held_noise else {}),
            **({"prior": prior} if prior is not None else {}),
        },
    )

def learner_settings(level) -> dict[str, Any]:
    """``learner_config_dict`` of one level for ``TwoRatePPOLearner``."""
    return {VALUE_LR: level.vf_lr, MINIBATCH_SIZE: level.minibatch_size,
            NUM_EPOCHS: level.num_epochs, KL_EARLY_STOP: level.kl_early_stop}

def loss_settings(level) -> dict[str, Any]:
    return {
        "lr": level.lr,
        "clip_param": level.clip_param,
        "gamma": level.gamma,
        "lambda_": level.gae_lambda,
        "entropy_coeff": level.entropy_coeff,
        "vf_loss_coeff": level.vf_loss_coeff,
        "vf_clip_param": math.inf if level.vf_clip_param is None else level.vf_clip_param,
        "kl_coeff": level.kl_coeff,
        "kl_target": level.kl_target,
    }
