"""What the online estimators share: the noise levels they assume, and the check of a prior covariance."""

from __future__ import annotations

import numpy as np

from graspsim.errors import ConfigError


def noise_levels(scenario):
    """(sigma_w [N], sigma_p [m], sigma_v [m/s]) of the scenario's noise, scaled on the belief."""
    tis = scenario.belief  # the controllers' model, never the plant (presets)
    n = scenario.noise
    return (n.input_pct / 100 * tis.peak_force, n.output_pct / 100 * tis.max_position,
            n.output_pct / 100 * tis.max_velocity)


def require_pd(field: str, value, n: int) -> np.ndarray:
    """A symmetric positive-definite (n, n) matrix from ``value`` (n*n numbers, row-major)."""
    allowed = (f"allowed: a symmetric positive-definite {n}x{n} matrix, {n * n} comma-separated "
               "numbers row by row")
    try:
        a = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise ConfigError(field, value, allowed) from None
    if a.size != n * n or not np.all(np.isfinite(a)):
        raise ConfigError(field, value, allowed)
    a = a.reshape(n, n)
    if not np.allclose(a, a.T, rtol=1e-12, atol=0.0):
        raise ConfigError(field, value, allowed)
    try:
        np.linalg.cholesky(a)
    except np.linalg.LinAlgError:
        raise ConfigError(field, value, allowed) from None
    return a
