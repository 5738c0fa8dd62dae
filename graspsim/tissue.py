"""The tissue law and the plant dynamics f(x) + g(x) u, written once (Eq. 1-3, 5).

Each function is written with ``np.exp`` on scalars, so the same source serves
three callers:

* numpy, on floats and arrays;
* numba, which compiles these very functions into the fast closed loop
  (``register_jitable``: called from Python they run as written, called from
  compiled code numba compiles them; see :mod:`graspsim.fastloop`);
* CasADi, through :func:`casadi_dynamics`, which evaluates the same functions on
  symbolic ``SX``/``MX`` values (CasADi maps ``np.exp`` onto ``casadi.exp``).

``tests/test_tissue.py`` checks the numpy and CasADi forms equal on random states.
"""

from __future__ import annotations

import warnings

import numpy as np
from numba.extending import register_jitable

from graspsim.params import TissueParams


@register_jitable(inline="always")
def tissue_force(p, alpha, beta):
    """Static tissue force alpha (exp(beta p) - 1) in [N] at position ``p`` [m] (Eq. 1)."""
    return alpha * (np.exp(beta * p) - 1.0)


@register_jitable(inline="always")
def tissue_stiffness(p, alpha, beta):
    """d(tissue_force)/dp = alpha beta exp(beta p) in [N/m]."""
    return alpha * beta * np.exp(beta * p)


@register_jitable(inline="always")
def acceleration(x1, x2, u, mass, damping, alpha, beta):
    """Second row of f(x) + g(x) u, Eq. 3: x2' in [m/s^2] for force ``u`` [N]."""
    # times 1/m rather than divided by m: the reciprocal is hoisted out of compiled loops
    # (and it is what MuJoCo does with its inverse mass diagonal)
    return (u - damping * x2 - tissue_force(x1, alpha, beta)) * (1.0 / mass)


@register_jitable(inline="always")
def steady_input(p, alpha, beta):
    """u_r of Eq. 5: the force that holds the jaw still at ``p`` [m], in [N]."""
    return tissue_force(p, alpha, beta)


def steady_position(u, alpha, beta):
    """Inverse of Eq. 5: the position [m] that a constant force ``u`` [N] holds."""
    return np.log1p(np.asarray(u) / alpha) / beta


@register_jitable(inline="always")
def inverse_dynamics(x1, x2, a, mass, damping, alpha, beta):
    """Force [N] that gives acceleration ``a`` at state (x1, x2): Eq. 1 solved for u."""
    return mass * a + damping * x2 + tissue_force(x1, alpha, beta)


def dynamics(x, u, tissue: TissueParams):
    """f(x) + g(x) u of Eq. 2-3 for numpy: ``x`` of shape (2,) or (2, n), returns the same shape."""
    x = np.asarray(x, dtype=float)
    m, d, a, b, _ = tissue.as_array()
    return np.stack([x[1], acceleration(x[0], x[1], u, m, d, a, b)])


def casadi_dynamics(tissue: TissueParams):
    """The same f(x) + g(x) u as a CasADi ``Function('f', [x(2), u(1)], [xdot(2)])``."""
    import casadi as ca

    x = ca.SX.sym("x", 2)
    u = ca.SX.sym("u")
    m, d, a, b, _ = tissue.as_array()
    with warnings.catch_warnings():
        # CasADi warns that np.exp on a symbol follows its "legacy" rule, which is
        # exactly what we want: the result is casadi.exp of the symbol.
        warnings.simplefilter("ignore", FutureWarning)
        xdot = ca.vertcat(x[1], acceleration(x[0], x[1], u, m, d, a, b))
    return ca.Function("f", [x, u], [xdot], ["x", "u"], ["xdot"])


def casadi_tissue_force(tissue: TissueParams):
    """Eq. 1's static force as ``Function('force', [p], [F])``, from :func:`tissue_force`."""
    import casadi as ca

    p = ca.SX.sym("p")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", FutureWarning)
        f = tissue_force(p, tissue.alpha, tissue.beta)
    return ca.Function("force", [p], [f], ["p"], ["F"])


def linearization(p0: float, tissue: TissueParams) -> tuple[np.ndarray, np.ndarray]:
    """(A, B) of x' = f(x) + g(x) u about the rest state (p0, 0) held by u_r(p0)."""
    m, d, a, b, _ = tissue.as_array()
    k = tissue_stiffness(p0, a, b)
    A = np.array([[0.0, 1.0], [-k / m, -d / m]])
    B = np.array([[0.0], [1.0 / m]])
    return A, B
