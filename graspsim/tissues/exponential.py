"""``exponential``: the paper's tissue, F = alpha (exp(beta p) - 1) (Eq. 1-2), and its plant.

The one definition of the paper's law: its parameter record (:class:`ExponentialParams`, the
liver values of Sec. V), its force and stiffness, Eq. 5's steady input and its inverse, and
the paper's 2-state plant f(x) + g(x) u on it (Eq. 2-3), which every backend and controller
calls. :class:`graspsim.params.TissueParams` is the jaw (m, d), the actuator limit and this
law's alpha, beta; :attr:`graspsim.params.TissueParams.law` is its record here.

Each function is written with ``np.exp`` on scalars, so the same source serves three callers:

* numpy, on floats and arrays;
* numba, which compiles these very functions into the fast closed loop
  (``register_jitable``: called from Python they run as written, called from
  compiled code numba compiles them; see :mod:`graspsim.fastloop`);
* CasADi, through :func:`casadi_dynamics`, which evaluates the same functions on
  symbolic ``SX``/``MX`` values (CasADi maps ``np.exp`` onto ``casadi.exp``).

``tests/test_tissue.py`` checks the numpy and CasADi forms equal on random states; as a
:mod:`graspsim.tissues` model (no internal states, :func:`force` is :func:`tissue_force`), a
plant on this law is the paper's plant bit for bit (``tests/test_tissues.py``).

Off the tissue (p < 0) the law is continued as the paper writes it: the force is
alpha (exp(beta p) - 1) < 0, a pull that tends to -alpha as p -> -inf. This is what
the ODE and MuJoCo plants do; it keeps Eq. 2 smooth for feedback linearization and the
CasADi problems.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from numba.extending import register_jitable

from graspsim.tissues.base import TissueModel, TissueRecord, check_number, jaw_acceleration, set_field

if TYPE_CHECKING:
    from graspsim.params import TissueParams

NAME = "exponential"


@dataclass(frozen=True)
class ExponentialParams(TissueRecord):
    """The exponential law of Eq. 1; defaults are the liver values of Sec. V."""

    model = NAME

    alpha: float = 25.0
    """alpha: force scale in [N] (Sec. V, liver)."""
    beta: float = 15.0
    """beta: stiffening rate in [1/m] (Sec. V, liver)."""

    def __post_init__(self) -> None:
        set_field(self, "alpha", check_number(NAME, "alpha", self.alpha, low=0.0, strict=True))
        set_field(self, "beta", check_number(NAME, "beta", self.beta, low=0.0, strict=True))

    def packed(self) -> np.ndarray:
        """``prm = [alpha, beta]``."""
        return np.array([self.alpha, self.beta], dtype=np.float64)


# ----------------------------------------------------------------------------- the law


@register_jitable(inline="always")
def tissue_force(p, alpha, beta):
    """Static tissue force alpha (exp(beta p) - 1) in [N] at position ``p`` [m] (Eq. 1)."""
    return alpha * (np.exp(beta * p) - 1.0)


@register_jitable(inline="always")
def tissue_stiffness(p, alpha, beta):
    """d(tissue_force)/dp = alpha beta exp(beta p) in [N/m]."""
    return alpha * beta * np.exp(beta * p)


@register_jitable(inline="always")
def steady_input(p, alpha, beta):
    """u_r of Eq. 5: the force that holds the jaw still at ``p`` [m], in [N]."""
    return tissue_force(p, alpha, beta)


def steady_position(u, alpha, beta):
    """Inverse of Eq. 5: the position [m] that a constant force ``u`` [N] holds."""
    return np.log1p(np.asarray(u) / alpha) / beta


@register_jitable(inline="always")
def force(p, v, z, prm):
    """The registry's form of the law: :func:`tissue_force` at ``prm = [alpha, beta]`` (Eq. 1)."""
    return tissue_force(p, prm[0], prm[1])


@register_jitable(inline="always")
def internal_rate(i, p, v, z, prm):
    """No internal states: never called (returns 0)."""
    return 0.0


MODEL = TissueModel(
    name=NAME,
    params=ExponentialParams,
    force=force,
    internal_rate=internal_rate,
    summary="alpha (exp(beta p) - 1): the paper's memoryless exponential law (Eq. 1-2)",
)


# ----------------------------------------------------------------------------- the paper's plant


@register_jitable(inline="always")
def acceleration(x1, x2, u, mass, damping, alpha, beta):
    """Second row of f(x) + g(x) u, Eq. 3: x2' in [m/s^2] for force ``u`` [N]
    (:func:`graspsim.tissues.base.jaw_acceleration` under :func:`tissue_force`)."""
    return jaw_acceleration(x2, u, tissue_force(x1, alpha, beta), mass, damping)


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


def linearization(p0: float, tissue: TissueParams) -> tuple[np.ndarray, np.ndarray]:
    """(A, B) of x' = f(x) + g(x) u about the rest state (p0, 0) held by u_r(p0)."""
    m, d, a, b, _ = tissue.as_array()
    k = tissue_stiffness(p0, a, b)
    A = np.array([[0.0, 1.0], [-k / m, -d / m]])
    B = np.array([[0.0], [1.0 / m]])
    return A, B
