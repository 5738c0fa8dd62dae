"""Input and output noise streams from one seed (Sec. V: zero-mean, white, Gaussian, uncorrelated).

Noise levels are standard deviations in percent of a full-scale value: of the
peak force for the input, of the maximum position (73.24 mm) for the measured
position, of the maximum velocity (73.24 mm/s) for a measured velocity. Each
draw is held over one sample period. The input and the output streams come
from independent children of ``numpy.random.SeedSequence(seed)``, and the
standard normal draws do not depend on the noise level: the same seed gives
the same realisation, scaled, at every level and for every controller (common
random numbers, so controllers can be compared seed by seed).

Levels are capped at :data:`MAX_NOISE_PCT` = 100 %: a standard deviation as large
as the full-scale value itself (50 N of input noise is the actuator's whole range;
73.24 mm of position noise is the whole stroke). Beyond it the noise alone
saturates the actuator or swamps the sensor, and nothing is left to compare.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

from graspsim.errors import ConfigError
from graspsim.params import TissueParams

MAX_NOISE_PCT = 100.0
"""Largest noise level in [%] of full scale: a standard deviation equal to the full-scale value."""

NOISE_RANGE = f"allowed: a standard deviation in [0, {MAX_NOISE_PCT:g}] % of full scale"
"""What a noise level may be, as the error messages say it."""


def validate_noise_level(field: str, value: object) -> float:
    """A noise level in [%]: a finite number in [0, :data:`MAX_NOISE_PCT`]."""
    ok = isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(value, bool)
    if not ok or not (0.0 <= float(value) <= MAX_NOISE_PCT):
        raise ConfigError(field, value, NOISE_RANGE)
    return float(value)


@dataclass(frozen=True)
class NoiseSpec:
    """Noise levels, each a standard deviation in [%] of its full-scale value."""

    input_pct: float = 0.0
    """Input noise std in [%] of the peak force (50 N)."""
    output_pct: float = 0.0
    """Output noise std in [%] of the maximum position (and of the maximum velocity)."""

    def __post_init__(self) -> None:
        validate_noise_level("input_noise", self.input_pct)
        validate_noise_level("output_noise", self.output_pct)


@dataclass(frozen=True)
class NoiseDraw:
    """One realisation of every noise stream, in SI units, each of shape (N,)."""

    input: np.ndarray
    """Force added to the command in [N]."""
    position: np.ndarray
    """Added to the measured position in [m]."""
    velocity: np.ndarray
    """Added to the measured velocity in [m/s]."""


def validate_seed(seed: object) -> int:
    """Seeds are integers >= 0."""
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ConfigError("seed", seed, "allowed: an integer >= 0")
    return int(seed)


@functools.lru_cache(maxsize=20)  # <= 3.2 MB each at 200,000 samples: a map's 10 seeds, both streams
def standard_normals(seed: int, n: int, stream: int) -> np.ndarray:
    """The standard normal draws of one stream of ``seed``, read-only and cached per process:
    ``stream`` 0 the input's (n,), 1 the output's (n, 2) (position, velocity). The streams are
    the two children of ``numpy.random.SeedSequence(seed)``.

    Every run of a sweep with the same seed (every cell, every controller) scales the same draws
    (common random numbers), so a process draws each seed once: ~7 ms a run at 200,000 samples.
    """
    child = np.random.SeedSequence(seed).spawn(2)[stream]
    z = np.random.default_rng(child).standard_normal(n if stream == 0 else (n, 2))
    z.flags.writeable = False
    return z


def draw_noise(spec: NoiseSpec, n: int, *, seed: int, tissue: TissueParams) -> NoiseDraw:
    """Noise for ``n`` sample periods at the levels of ``spec``, reproducible from ``seed``.

    A stream at level 0 is all zeros and is not drawn (the streams are independent
    children of the seed, so skipping one changes no other). The arrays are the caller's own.
    """
    seed = validate_seed(seed)
    s_in = spec.input_pct / 100.0 * tissue.peak_force
    s_p = spec.output_pct / 100.0 * tissue.max_position
    s_v = spec.output_pct / 100.0 * tissue.max_velocity
    w = s_in * standard_normals(seed, n, 0) if s_in > 0 else np.zeros(n)
    if s_p > 0 or s_v > 0:
        z_out = standard_normals(seed, n, 1)
        vp, vv = s_p * z_out[:, 0], s_v * z_out[:, 1]
    else:
        vp, vv = np.zeros(n), np.zeros(n)
    return NoiseDraw(input=w, position=vp, velocity=vv)
