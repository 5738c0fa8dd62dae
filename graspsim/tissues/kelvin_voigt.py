"""``kelvin-voigt``: a linear spring and damper in parallel, F = k p + c p', the linear limit.

No internal states. Its responses have closed forms (``tests/test_tissues.py``):
with the jaw, m p'' + (d + c) p' + k p = u is a damped oscillator; without mass
(m -> 0, d = 0) a force step F gives the classical creep p(t) = F/k (1 - exp(-k t / c)).

Defaults: the paper's law linearised at p = 0. The slope of Eq. 1 there is
k = alpha beta = 25 N x 15 1/m = 375 N/m (Sec. V, liver); the jaw already carries
the paper's tissue viscosity d = 0.5 kg/s (Eq. 1), so the extra damper defaults to
c = 0 and the default plant is exactly the linearisation of the paper's plant about
the rest state (graspsim.tissues.exponential.linearization at p0 = 0). Give c > 0 for a
viscoelastic solid.

Off the tissue (p < 0) the law is continued linearly (a bilateral spring), as the
exponential law is continued: the closed forms hold across p = 0.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba.extending import register_jitable

from graspsim.tissues.base import TissueModel, TissueRecord, check_number, set_field

NAME = "kelvin-voigt"


@dataclass(frozen=True)
class KelvinVoigtParams(TissueRecord):
    """Spring k and damper c in parallel; defaults linearise Eq. 1 at p = 0."""

    model = NAME

    k: float = 375.0
    """k: spring stiffness in [N/m] (alpha beta of Sec. V: the slope of Eq. 1 at p = 0)."""
    c: float = 0.0
    """c: damper coefficient in [N s/m], on top of the jaw's damping d (0: the linear limit)."""

    def __post_init__(self) -> None:
        set_field(self, "k", check_number(NAME, "k", self.k, low=0.0, strict=True))
        set_field(self, "c", check_number(NAME, "c", self.c, low=0.0, strict=False))

    def packed(self) -> np.ndarray:
        """``prm = [k, c]``."""
        return np.array([self.k, self.c], dtype=np.float64)


@register_jitable(inline="always")
def force(p, v, z, prm):
    """k p + c v in [N]."""
    return prm[0] * p + prm[1] * v


@register_jitable(inline="always")
def internal_rate(i, p, v, z, prm):
    """No internal states: never called (returns 0)."""
    return 0.0


MODEL = TissueModel(
    name=NAME,
    params=KelvinVoigtParams,
    force=force,
    internal_rate=internal_rate,
    summary="k p + c p': linear spring and damper in parallel, the linear limit",
)
