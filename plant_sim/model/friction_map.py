"""The Coulomb friction level along each rod: the "uneven contact surface".

Fc(x) = load * Fc * (1 + smooth harmonics + waviness + micro-roughness + rough patches)
+ the cable's drag and snags, Fs(x) - Fc(x) = load * (Fs - Fc) * (1 + micro-roughness): waviness and roughness are Gaussian random fields
of 150 um and 2 um correlation, rough patches rare Poisson bumps ~0.2 mm wide, drawn from
(seed, axis) so the same seed always gives the same rod. Tabulated on a fine grid
and interpolated linearly by the kernel. With it, the washboard f_rod(x) (none by default).
"""

from __future__ import annotations

import numpy as np

from .params import AxisMechanics, FrictionParams, TravelParams


def coulomb_map(friction: FrictionParams, travel: TravelParams, seed: int, axis: int,
                mechanics: AxisMechanics):
    """Return (grid start x0 in m, grid step in m, [Fc(x), Fs(x) - Fc(x), f_rod(x)] in N) for one axis.
    f_rod is the washboard: the tangential force of the rod's waviness under the preload."""
    rng = np.random.default_rng([seed, axis, 0xF1C])
    half = travel.hard_limit + friction.map_margin
    x = np.arange(-half, half + friction.map_step, friction.map_step)
    shape = np.ones_like(x)
    for wavelength in friction.harmonic_wavelengths[: friction.n_harmonics]:
        phase = rng.uniform(0.0, 2.0 * np.pi)
        shape += friction.harmonic_amplitude * np.sin(2.0 * np.pi * x / wavelength + phase)
    shape += friction.waviness_amplitude * _correlated_noise(rng, x.size, friction.waviness_correlation / friction.map_step)
    smooth = shape.copy()
    rough = _correlated_noise(rng, x.size, friction.roughness_correlation / friction.map_step)
    shape += friction.coulomb_roughness * rough
    shape += _rough_patches(rng, x, friction)
    load = mechanics.load
    cable = _cable_drag(x, mechanics, np.random.default_rng([seed, axis, 0xCAB]))  # its own draws: the rod's stay
    coulomb = load * friction.Fc * np.clip(shape, friction.coulomb_floor, None) + cable
    stiction_excess = load * (friction.Fs_over_Fc - 1.0) * friction.Fc * np.clip(1.0 + friction.stiction_roughness * rough, 0.0, None)
    position_force = _washboard(x, smooth, friction, seed, axis, load) + _cable_flip(x, mechanics)
    return float(x[0]), friction.map_step, np.stack([coulomb, stiction_excess, position_force])


def _washboard(x: np.ndarray, smooth: np.ndarray, friction: FrictionParams, seed: int, axis: int,
               load: float) -> np.ndarray:
    """N*h'(x): a Gaussian field of the washboard's std and correlation (its own random
    stream, so the friction maps stay those of a rod without it), bounded by a fraction of
    the smooth Coulomb level (without the micro-roughness, which the bristles average):
    no slope of the rod is steeper than the friction angle."""
    if friction.washboard_force == 0.0:
        return np.zeros_like(x)
    field = friction.washboard_force * _correlated_noise(
        np.random.default_rng([seed, axis, 0xB0A2D]), x.size, friction.washboard_correlation / friction.map_step)
    bound = friction.washboard_bound * friction.Fc * np.clip(smooth, friction.coulomb_floor, None)
    return load * np.clip(field, -bound, bound)


def _cable_drag(x: np.ndarray, mechanics: AxisMechanics, rng) -> np.ndarray:
    """The cable, free near the centre, is pulled through its channel once the stage has gone
    past its slack towards +: a drag growing as the square of the distance past the slack,
    and snags, where the cable catches in its channel (creases, the channel's joints): Poisson
    places past the slack, uniform heights, Gaussian shape."""
    past = x - mechanics.cable_slack
    out = mechanics.cable_drag * np.clip(past / (40e-3 - mechanics.cable_slack), 0.0, None) ** 2
    snags = np.zeros_like(x)
    count = rng.poisson(mechanics.cable_snag_density * max(0.0, x[-1] - mechanics.cable_slack))
    for centre, height in zip(rng.uniform(mechanics.cable_slack, x[-1], count), rng.uniform(*mechanics.cable_snag_height, count)):
        near = np.abs(x - centre) < 4 * mechanics.cable_snag_width
        # the cable catches on one snag at a time: where two overlap, the worse one holds
        snags[near] = np.maximum(snags[near], height * np.exp(-(((x[near] - centre) / mechanics.cable_snag_width) ** 2)))
    return np.where(past > 0, out + snags, 0.0)


def _cable_flip(x: np.ndarray, mechanics: AxisMechanics) -> np.ndarray:
    """At the - end the cable's loop flips over (an over-centre spring): past cable_flip_at it
    pushes the stage toward -x, building up to cable_flip_force over cable_flip_length, and
    relaxes again (the flipped loop straightens) over the second half of cable_flip_reach."""
    past = mechanics.cable_flip_at - x
    half = mechanics.cable_flip_reach / 2
    return -mechanics.cable_flip_force * _smoothstep(past / mechanics.cable_flip_length) * (1.0 - _smoothstep((past - half) / half))


def _smoothstep(s: np.ndarray) -> np.ndarray:
    s = np.clip(s, 0.0, 1.0)
    return s * s * (3.0 - 2.0 * s)


def _rough_patches(rng, x: np.ndarray, friction: FrictionParams) -> np.ndarray:
    """Rare rough patches: Poisson places, uniform heights, Gaussian shape."""
    out = np.zeros_like(x)
    count = rng.poisson(friction.patch_density * (x[-1] - x[0]))
    centres = rng.uniform(x[0], x[-1], count)
    heights = rng.uniform(*friction.patch_height, count)
    half = int(4 * friction.patch_width / friction.map_step)
    for centre, height in zip(centres, heights):
        i = int((centre - x[0]) / friction.map_step)
        lo, hi = max(0, i - half), min(x.size, i + half + 1)
        out[lo:hi] += height * np.exp(-(((x[lo:hi] - centre) / friction.patch_width) ** 2))
    return out


def _correlated_noise(rng, n: int, correlation_samples: float) -> np.ndarray:
    """Unit-variance Gaussian noise with a Gaussian autocorrelation of the given length."""
    width = max(1, int(4 * correlation_samples))
    taps = np.exp(-0.5 * (np.arange(-width, width + 1) / correlation_samples) ** 2)
    white = rng.standard_normal(n + 2 * width)
    field = np.convolve(white, taps, mode="valid")
    return (field - field.mean()) / field.std()
