"""Seeded 1-D Perlin noise (pipeline/noise.py)."""

from __future__ import annotations

import numpy as np
import pytest

from pipeline.config import NoiseParams
from pipeline.noise import REFERENCE_NOISE, gradient_noise_1d, perlin_noise


def noise(seed: int, n_steps: int = 100, **kw) -> np.ndarray:
    return perlin_noise(np.random.default_rng(seed), n_steps, NoiseParams(**kw))


def test_shape_seed_and_channel_mask():
    a, b, c = noise(1), noise(1), noise(2)
    assert a.shape == (100, 4)
    np.testing.assert_array_equal(a, b)
    assert not np.allclose(a, c)
    assert np.all(a[:, 3] == 0.0)  # the gripper channel is off by default
    assert np.all(np.abs(a[:, :3]).max(axis=0) > 0)
    assert np.all(noise(1, channels=[False, True, False, True])[:, [0, 2]] == 0.0)


@pytest.mark.parametrize("octaves", [1, 2, 4])
def test_bounded_by_amplitude(octaves):
    x = np.concatenate([noise(s, octaves=octaves, amplitude=0.4) for s in range(50)])
    assert np.abs(x).max() <= 0.4 + 1e-12
    assert np.abs(x).max() > 0.2  # and it uses a good part of the range


def test_gradient_noise_is_zero_on_the_lattice_and_smooth():
    rng = np.random.default_rng(0)
    grads = rng.uniform(-1, 1, size=(12, 3))
    lattice = np.repeat(np.arange(10.0)[:, None], 3, axis=1)
    np.testing.assert_allclose(gradient_noise_1d(lattice, grads), 0.0, atol=1e-12)
    x = np.repeat(np.linspace(0, 10, 2001)[:, None], 3, axis=1)
    v = gradient_noise_1d(x, grads)
    assert np.abs(np.diff(v, axis=0)).max() < 0.02  # continuous: no jumps between cells
    assert np.abs(v).max() <= 1.0


def test_temporally_correlated():
    x = noise(3, n_steps=2000, amplitude=1.0)[:, 0]
    lag1 = np.corrcoef(x[:-1], x[1:])[0, 1]
    lag_period = np.corrcoef(x[:-40], x[40:])[0, 1]
    assert lag1 > 0.9  # neighbouring steps nearly equal
    assert abs(lag_period) < lag1  # decorrelates over a couple of periods


def test_reference_setting_is_a_tiny_drift():
    runs = [perlin_noise(np.random.default_rng(s), 100, REFERENCE_NOISE) for s in range(100)]
    assert all(np.all(r[0] == 0.0) for r in runs)  # starts at a lattice point, like pnoise1(0)
    peak = max(np.abs(r).max() for r in runs)
    assert peak < 0.2  # REFERENCE.md: a drift of at most ~0.04-0.08 action units per episode


def test_channel_count_must_match():
    with pytest.raises(ValueError, match="noise.channels"):
        perlin_noise(np.random.default_rng(0), 10, NoiseParams(), n_channels=3)
