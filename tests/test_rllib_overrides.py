"""An upgrade of Ray fails loudly where pipeline/rl overrides private RLlib methods."""

from __future__ import annotations

import pytest

from pipeline.rl.rllib_overrides import (CHECKED_RAY_VERSION, OVERRIDES, RLlibVersionError,
                                         check_rllib)


def test_the_installed_ray_is_the_checked_one_and_has_every_overridden_method():
    check_rllib()  # raises otherwise


def test_another_ray_version_names_every_override_to_recheck(monkeypatch):
    monkeypatch.delenv("RESKILL_UNCHECKED_RAY", raising=False)
    with pytest.raises(RLlibVersionError) as raised:
        check_rllib("2.99.0")
    message = str(raised.value)
    assert "Ray 2.99.0 is installed" in message and CHECKED_RAY_VERSION in message
    for ours, overridden in OVERRIDES.items():
        assert ours in message
        assert all(f"{cls}.{method}" in message for _, cls, method in overridden)


def test_a_vanished_method_is_named(monkeypatch):
    # as if RLlib had renamed a method: the override list names one it does not have
    monkeypatch.delenv("RESKILL_UNCHECKED_RAY", raising=False)
    runner = "ray.rllib.env.multi_agent_env_runner"
    monkeypatch.setitem(OVERRIDES, "pipeline/rl/envs/runners.py",
                        [*OVERRIDES["pipeline/rl/envs/runners.py"],
                         (runner, "MultiAgentEnvRunner", "_renamed_in_a_later_ray")])
    with pytest.raises(RLlibVersionError, match=r"pipeline/rl/envs/runners.py: "
                       r"MultiAgentEnvRunner._renamed_in_a_later_ray \(gone\)"):
        check_rllib(CHECKED_RAY_VERSION)


def test_the_escape_hatch_warns_instead(monkeypatch):
    monkeypatch.setenv("RESKILL_UNCHECKED_RAY", "1")
    with pytest.warns(UserWarning, match="RESKILL_UNCHECKED_RAY=1: Ray 2.99.0 is installed"):
        check_rllib("2.99.0")


def test_sac_still_refuses_a_buffer_class_so_the_buffers_are_swapped_in_after_setup():
    """``ReSkillSAC.setup`` and ``HAC.setup`` put the project's buffers in place by class swap
    because RLlib's SACConfig.validate (Ray 2.60, new API stack) takes only the names of RLlib's
    own episode buffers. Once it accepts a subclass, name it in ``replay_buffer_config`` instead
    and this test fails to say so."""
    from ray.rllib.algorithms.sac import SACConfig

    from pipeline.rl.replay.episodes import FastEpisodeReplayBuffer

    SACConfig().environment("CartPole-v1").validate()  # RLlib's own name is accepted
    config = SACConfig().environment("CartPole-v1").training(
        replay_buffer_config={"type": FastEpisodeReplayBuffer})
    with pytest.raises(ValueError, match="replay buffer must be of type `EpisodeReplayBuffer`"):
        config.validate()
