"""Tissue, actuator and cost parameters: frozen, validated, paper defaults.

Every default cites the paper (``shared/paper/soft-tissue-grasping-paper.md``):
the liver parameters and the 50 N peak force of Sec. V, the weights of Eq. 25.
Units are SI throughout: m, m/s, N, s, kg.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

from graspsim.errors import require_nonnegative, require_positive
from graspsim.tissues.exponential import ExponentialParams


@dataclass(frozen=True)
class TissueParams:
    """The paper's plant, Eq. 1: the lumped jaw (m, d) and its actuator limit on the exponential
    law's alpha, beta (liver values of Sec. V). The law itself, its record and its defaults, is
    :mod:`graspsim.tissues.exponential`; :attr:`law` is this plant's record of it."""

    mass: float = 2.0
    """m: lumped mass of the jaw and tissue in [kg]."""
    damping: float = 0.5
    """d: tissue viscosity in [kg/s] (= N s/m)."""
    alpha: float = ExponentialParams.alpha
    """alpha: force scale of the exponential law in [N]; default: the law's, ``ExponentialParams``."""
    beta: float = ExponentialParams.beta
    """beta: stiffening rate of the exponential law in [1/m]; default: the law's, ``ExponentialParams``."""
    peak_force: float = 50.0
    """Largest force the actuator can apply, in [N] (Sec. V: "maximum control input is 50N")."""

    def __post_init__(self) -> None:
        for f in fields(self):
            require_positive(f"tissue.{f.name}", getattr(self, f.name))

    @property
    def law(self) -> ExponentialParams:
        """The tissue law of this plant as a :mod:`graspsim.tissues` record (its alpha and beta)."""
        return ExponentialParams(alpha=self.alpha, beta=self.beta)

    @property
    def max_position(self) -> float:
        """Position the peak force holds, ln(1 + F/alpha)/beta in [m] (73.24 mm for liver)."""
        return math.log1p(self.peak_force / self.alpha) / self.beta

    @property
    def max_velocity(self) -> float:
        """Velocity scale of Sec. V in [m/s]: the paper takes 73.24 mm/s, i.e. max_position / 1 s."""
        return self.max_position / 1.0

    def as_array(self) -> tuple[float, float, float, float, float]:
        """(m, d, alpha, beta, peak_force) for compiled kernels."""
        return (self.mass, self.damping, self.alpha, self.beta, self.peak_force)


@dataclass(frozen=True)
class CostWeights:
    """Weights of the quadratic cost J, Eq. 4 with Q = diag(q1, q2), R = rho (Eq. 13, 25)."""

    position: float = 1.0
    """q1: weight on (x1 - x1r)^2 in [1/(m^2 s)]."""
    velocity: float = 1.0
    """q2: weight on (x2 - x2r)^2 in [s/m^2] (Q = I in Sec. V)."""
    control: float | None = None
    """rho: weight on (u - u_r)^2 in [1/(N^2 s)]; None means Eq. 25, (max_position/peak_force)^2."""

    def __post_init__(self) -> None:
        require_nonnegative("cost.position", self.position)
        require_nonnegative("cost.velocity", self.velocity)
        if self.control is not None:
            require_positive("cost.control", self.control)

    def rho(self, tissue: TissueParams) -> float:
        """Control weight rho in [1/(N^2 s)]; Eq. 25 gives 2.1456e-6 for the liver."""
        if self.control is not None:
            return self.control
        return (tissue.max_position / tissue.peak_force) ** 2
