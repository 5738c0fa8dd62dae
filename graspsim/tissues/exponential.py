"""``exponential``: the paper's tissue, F = alpha (exp(beta p) - 1) (Eq. 1-2), the default model.

No internal states: the plant is the paper's 2-state x = (p, v). The force is
:func:`graspsim.tissue.tissue_force` itself, so a plant on this model is the
paper's plant bit for bit (``tests/test_tissues.py``).

Off the tissue (p < 0) the law is continued as the paper writes it: the force is
alpha (exp(beta p) - 1) < 0, a pull that tends to -alpha as p -> -inf. This is what
the existing ODE and MuJoCo plants do; it keeps Eq. 2 smooth for feedback
linearization and the CasADi problems.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba.extending import register_jitable

from graspsim.params import TissueParams
from graspsim.tissue import tissue_force
from graspsim.tissues.base import TissueModel, TissueRecord, check_number, set_field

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

    @classmethod
    def from_tissue(cls, tissue: TissueParams) -> ExponentialParams:
        """The tissue law of a :class:`graspsim.params.TissueParams` (its alpha and beta)."""
        return cls(alpha=tissue.alpha, beta=tissue.beta)

    def packed(self) -> np.ndarray:
        """``prm = [alpha, beta]``."""
        return np.array([self.alpha, self.beta], dtype=np.float64)


@register_jitable(inline="always")
def force(p, v, z, prm):
    """alpha (exp(beta p) - 1) in [N] (Eq. 1), via :func:`graspsim.tissue.tissue_force`."""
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
