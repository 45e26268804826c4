"""Seeded 1-D Perlin (gradient) noise for the collection controllers' actions.

One call draws the noise for a whole episode and every action channel at once:
``perlin_noise(rng, n_steps, params)`` returns an ``(n_steps, n_channels)`` float array.

Per octave k (0-based) and channel c the noise is classic 1-D gradient noise: random gradients
``g_i ~ U(-1, 1)`` sit on the integer lattice, the value between lattice points i and i + 1 at
fraction u is ``lerp(g_i * u, g_{i+1} * (u - 1), fade(u))`` with ``fade(u) = 6u^5 - 15u^4 +
10u^3``, doubled so that it spans [-1, 1]. Octave k is sampled at ``phase + t * 2**k / period``
and weighted ``persistence**k``; the weighted sum is divided by the sum of the weights (so it
stays in [-1, 1]) and multiplied by ``amplitude``. Channels switched off in ``params.channels``
are exactly zero. Everything comes from ``rng``: the same generator state gives the same noise.

The reference code's setting (3 octaves sampled at step/1000, times 0.5, starting at a lattice
point) is ``REFERENCE_NOISE``: over a 50-100 step episode it is a drift of a few hundredths of an
action unit. The default in ``params.yaml`` was chosen by measuring skill diversity
(``benchmarks/noise_diversity.py``, docs/decisions.md#perlin-noise).
"""

from __future__ import annotations

import numpy as np
from pydantic import Field

from pipeline.sections import NonNegativeFloat, PositiveFloat, PositiveInt, Section


class NoiseParams(Section):
    """Seeded 1-D Perlin noise added to the controllers' actions (pipeline/noise.py).

    Default chosen by measuring skill diversity (docs/decisions.md#perlin-noise). The reference code's
    setting is ``octaves=3, period=1000, amplitude=0.5, random_phase=false``: sampled at
    step/1000 it is a drift of a few hundredths of an action unit per episode.
    """

    octaves: PositiveInt = 2
    """Octaves summed; octave k runs 2**k times faster with weight persistence**k."""
    period: PositiveFloat = 20.0
    """Env steps per noise period of the first (slowest) octave."""
    amplitude: NonNegativeFloat = 0.2
    """Peak absolute noise in action units (the octave sum is normalised to [-1, 1] first)."""
    persistence: PositiveFloat = 0.5
    """Weight ratio between consecutive octaves."""
    random_phase: bool = True
    """Start each octave and channel at a random point of its lattice (false: at a lattice
    point, where Perlin noise is 0: the noise then starts at 0 as in the reference code)."""
    channels: list[bool] = Field(default=[True, True, True, False], min_length=1)
    """Per action channel: add noise or not (x, y, z on; the gripper off)."""

REFERENCE_NOISE = NoiseParams(
    octaves=3, period=1000.0, amplitude=0.5, persistence=0.5, random_phase=False
)
"""The reference implementation's setting, kept as a documented option."""


def _fade(u: np.ndarray) -> np.ndarray:
    return u * u * u * (u * (u * 6.0 - 15.0) + 10.0)


def gradient_noise_1d(x: np.ndarray, gradients: np.ndarray) -> np.ndarray:
    """1-D Perlin noise in [-1, 1] at positions ``x`` (shape (T, C), all >= 0).

    ``gradients[:, c]`` are channel c's lattice gradients; it needs ``floor(x.max()) + 2`` rows.
    """
    cell = np.floor(x).astype(np.int64)
    u = x - cell
    g0 = np.take_along_axis(gradients, cell, axis=0)
    g1 = np.take_along_axis(gradients, cell + 1, axis=0)
    n0 = g0 * u
    n1 = g1 * (u - 1.0)
    return 2.0 * (n0 + _fade(u) * (n1 - n0))


def perlin_noise(
    rng: np.random.Generator, n_steps: int, params: NoiseParams, n_channels: int | None = None
) -> np.ndarray:
    """Noise for ``n_steps`` steps x ``n_channels`` channels (default: ``len(params.channels)``).

    Returns float64 of shape (n_steps, n_channels); off channels are exactly 0.
    """
    n_channels = len(params.channels) if n_channels is None else n_channels
    if n_channels != len(params.channels):
        raise ValueError(
            f"noise.channels has {len(params.channels)} entries, the action has {n_channels}"
        )
    t = np.arange(n_steps, dtype=np.float64)[:, None]
    total = np.zeros((n_steps, n_channels))
    weight_sum = 0.0
    for k in range(params.octaves):
        speed = 2.0**k / params.period
        phase = rng.random((1, n_channels)) if params.random_phase else np.zeros((1, n_channels))
        x = phase + t * speed
        n_points = int(np.floor(phase.max() + max(n_steps - 1, 0) * speed)) + 2
        gradients = rng.uniform(-1.0, 1.0, size=(n_points, n_channels))
        weight = params.persistence**k
        total += weight * gradient_noise_1d(x, gradients)
        weight_sum += weight
    total *= params.amplitude / weight_sum
    total[:, ~np.asarray(params.channels, dtype=bool)] = 0.0
    return total
