"""``qlv``: Fung's quasi-linear viscoelasticity with an exponential elastic response.

Y. C. Fung, *Biomechanics: Mechanical Properties of Living Tissues*, Springer, 1981
(2nd ed. 1993), ch. 7. The force is the elastic response convolved with a reduced
relaxation function G (G(0) = 1):

    F(t) = integral_{-inf}^{t} G(t - s) d/ds F_e(p(s)) ds,
    F_e(p) = alpha (exp(beta p) - 1)                                       (Eq. 1)
    G(t) = g_inf + sum_i g_i exp(-t / tau_i),   g_inf = 1 - sum_i g_i      (Prony series)

Realisation with internal states. Put z_i(t) = integral exp(-(t - s)/tau_i) dF_e/ds ds,
the part of the elastic force that term i still remembers [N]. Differentiating,

    z_i' = F_e'(p) p' - z_i / tau_i = alpha beta exp(beta p) v - z_i / tau_i
    F    = g_inf F_e(p) + sum_i g_i z_i

so the plant has the state x = (p, v, z_1, ..., z_n): 2 + n states. z = 0 is the tissue
relaxed at its present position, whatever p is (``rest_state``). A fast squeeze sees
the instantaneous law F_e (all of it, G(0) = 1); a held position relaxes towards
g_inf F_e(p); a held force creeps to p = ln(1 + u / (g_inf alpha)) / beta. With every
g_i = 0 the model is the exponential law exactly.

Ramp-and-hold (the stress-relaxation test; derived and checked in
``tests/test_tissues.py``): for p = r t on [0, t_r], held at p_0 = r t_r after,
z_i(t) = alpha beta r (exp(beta r t) - exp(-t/tau_i)) / (beta r + 1/tau_i) during the
ramp and z_i(t_r) exp(-(t - t_r)/tau_i) in the hold.

Off the tissue (p < 0) the elastic response is continued as the paper's law is
(F_e < 0) and the states obey the same equations: each relaxes with its own tau_i
towards the (small) elastic response there. Nothing is switched at p = 0.

Defaults (chosen, not fitted: liver values of tau_i and g_i are not settled):
alpha = 25 N and beta = 15 1/m, the paper's liver law (Sec. V), as the elastic
response; two Prony terms tau = (0.5 s, 5 s) with
fractions g = (0.3, 0.2), so that a held squeeze sheds at most half its force
(g_inf = 0.5): after a step G(1 s) = 0.704 and G(8 s) = 0.540, i.e. most of the
relaxable force is gone within the 8-s hold of the paper's reference (Sec. II-B).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba.extending import register_jitable

from graspsim.errors import ConfigError
from graspsim.tissues.base import TissueModel, TissueRecord, check_number, check_series, set_field
from graspsim.tissues.exponential import tissue_force, tissue_stiffness

NAME = "qlv"


@dataclass(frozen=True)
class QLVParams(TissueRecord):
    """Exponential elastic response (alpha, beta) with a Prony relaxation (g_i, tau_i)."""

    model = NAME

    alpha: float = 25.0
    """alpha: force scale of the elastic response in [N] (Sec. V, liver)."""
    beta: float = 15.0
    """beta: stiffening rate of the elastic response in [1/m] (Sec. V, liver)."""
    g: tuple[float, ...] = (0.3, 0.2)
    """g_i: relaxation fractions of the Prony terms, dimensionless, each >= 0, sum <= 1."""
    tau: tuple[float, ...] = (0.5, 5.0)
    """tau_i: relaxation time constants in [s], each > 0, as many as g."""

    def __post_init__(self) -> None:
        set_field(self, "alpha", check_number(NAME, "alpha", self.alpha, low=0.0, strict=True))
        set_field(self, "beta", check_number(NAME, "beta", self.beta, low=0.0, strict=True))
        g = check_series(NAME, "g", self.g, low=0.0, strict=False)
        tau = check_series(NAME, "tau", self.tau, low=0.0, strict=True)
        if len(g) != len(tau):
            raise ConfigError(
                f"tissue.{NAME}.tau",
                list(tau),
                f"allowed: as many time constants as fractions g ({len(g)})",
            )
        if math.fsum(g) > 1.0:
            raise ConfigError(
                f"tissue.{NAME}.g", list(g), "allowed: relaxation fractions that sum to at most 1"
            )
        set_field(self, "g", g)
        set_field(self, "tau", tau)

    @property
    def n_internal(self) -> int:
        """One internal state per Prony term."""
        return len(self.tau)

    @property
    def g_inf(self) -> float:
        """g_inf = 1 - sum g_i: the fraction of the elastic force that never relaxes."""
        return 1.0 - math.fsum(self.g)

    def packed(self) -> np.ndarray:
        """``prm = [alpha, beta, g_inf, g_1..g_n, 1/tau_1..1/tau_n]`` (length 3 + 2n).

        The relaxation rates 1/tau_i [1/s] rather than tau_i: a multiplication in the RK4's
        inner loop instead of a division (with divisions the compiled QLV step took 2x longer).
        """
        rates = [1.0 / t for t in self.tau]
        return np.array([self.alpha, self.beta, self.g_inf, *self.g, *rates], dtype=np.float64)

    def relaxation(self, t):
        """G(t) = g_inf + sum g_i exp(-t/tau_i), dimensionless, for ``t`` [s] >= 0."""
        t = np.asarray(t, dtype=float)
        return self.g_inf + sum(gi * np.exp(-t / ti) for gi, ti in zip(self.g, self.tau))


@register_jitable(inline="always")
def force(p, v, z, prm):
    """g_inf F_e(p) + sum_i g_i z_i in [N], F_e the exponential law of Eq. 1."""
    f = prm[2] * tissue_force(p, prm[0], prm[1])
    for i in range(len(z)):
        f = f + prm[3 + i] * z[i]
    return f


@register_jitable(inline="always")
def internal_rate(i, p, v, z, prm):
    """z_i' = alpha beta exp(beta p) v - z_i / tau_i in [N/s] (prm holds 1/tau_i)."""
    return tissue_stiffness(p, prm[0], prm[1]) * v - z[i] * prm[3 + len(z) + i]


MODEL = TissueModel(
    name=NAME,
    params=QLVParams,
    force=force,
    internal_rate=internal_rate,
    summary="Fung's QLV: exponential elastic response and a Prony relaxation, one state a term",
)
