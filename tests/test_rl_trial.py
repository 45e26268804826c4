"""The typed trial context and env specs: what a method builds from, and what its env reads."""

from __future__ import annotations

import pytest

from pipeline.config import load_params
from pipeline.rl.envs.spec import HACEnvSpec, HierarchyEnvSpec, TaskEnvSpec
from pipeline.rl.methods import get_method
from pipeline.rl.trial import SkillModelBlob, Trial

BLOB = {"config": {"horizon": 7}, "normalization": {"mean": [0.5, -1.0], "std": [2.0, 4.0]}}
"""The parts of a skill model file's dict that a trial reads (no weights: no env is built)."""


def trial(method_seed: int = 3) -> Trial:
    return Trial(load_params(), "slippery_push", method_seed, BLOB)


def test_a_trial_wraps_the_skill_models_dict_and_reads_it_typed():
    t = trial()
    assert isinstance(t.skills, SkillModelBlob) and t.skills.data is BLOB
    assert (t.skills.horizon, t.skills.obs_mean, t.skills.obs_std) == (7, [0.5, -1.0], [2.0, 4.0])
    assert t.env_id == "ReSkill/SlipperyPush-v0" and t.rl is t.params.rl
    assert t.with_seed(11).seed == 11 and t.with_seed(11).skills is t.skills and t.seed == 3
    with pytest.raises(TypeError, match="Trial.skills takes a SkillModelBlob, got list"):
        Trial(t.params, t.task, 0, [1, 2])


@pytest.mark.parametrize("name, spec_class", [
    ("ppo", TaskEnvSpec), ("parrot", TaskEnvSpec), ("reskill", HierarchyEnvSpec),
    ("reskill_no_residual", HierarchyEnvSpec), ("spirl", HierarchyEnvSpec), ("hac", HACEnvSpec)])
def test_each_methods_env_config_is_its_spec_and_reads_back_the_same(name, spec_class):
    t = trial()
    config = get_method(name).env_config(t)
    spec = spec_class.from_config(config)
    assert spec.to_config() == config, "every key the env reads is a field of its spec"
    assert (spec.task, spec.seed, spec.time_limit) == (t.env_id, 3, t.rl.time_limit)
    assert spec.normalize_observations is t.rl.normalize_observations


def test_the_hierarchys_spec_carries_the_method_and_the_skill_model():
    t = trial()
    spec = HierarchyEnvSpec.from_config(get_method("reskill").env_config(t))
    assert spec.skills is BLOB and spec.uses_prior and spec.uses_residual and spec.prior == "flow"
    assert spec.high_action_limit == t.rl.high_action_limit and spec.residual_weight == 0.0
    spirl = HierarchyEnvSpec.from_config(get_method("spirl").env_config(t))
    assert spirl.prior == "gaussian" and not spirl.uses_residual
    assert spirl.residual_noise_correlation is None


def test_a_spec_keeps_to_its_fields_and_needs_its_own():
    config = dict(get_method("ppo").env_config(trial()), poison_after=300, residual_weight=0.5)
    assert "poison_after" not in TaskEnvSpec.from_config(config).to_config()  # a wrapper's key
    with pytest.raises(TypeError, match="skills"):
        HierarchyEnvSpec.from_config(config)  # a flat config is no hierarchy's
