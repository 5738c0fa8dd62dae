"""Feedback linearization + deadbeat (FLDB), Sec. IV-B, Eq. 6-11.

The exact feedback linearization of Eq. 6, u = m v + d x2 + alpha exp(beta x1) - alpha,
turns Eq. 3 into y'' = v (Eq. 7): y = x1 has relative degree 2 (L_g h = 0,
L_g L_f h = 1/m; ``tests/test_fldb.py`` checks it with CasADi). The deadbeat outer
loop v = a1 x1 + a2 x2 + a3 r gives Eq. 8-9 and the closed loop

    T(s) = Y/R = a3 / (s^2 - a2 s - a1)                                     (Eq. 10)

with a1 = -(4.82/ts)^2, a2 = -1.82 * 4.82/ts, a3 = -a1 (Eq. 11), ts the settling
time of a step (0.1 s in Sec. V). r(t) is the reference position x1r(t).

The law is :func:`graspsim.controllers.core.laws.fldb_law`, which inverts the model through
:func:`graspsim.tissues.exponential.inverse_dynamics` (the physics is not written again here).
It is evaluated at each sample t_k on the measured (y1, y2) and held over the
period, so the sampled closed loop follows T(s) up to an O(dt) error.

Layout handed to the law: params = (m, d, alpha, beta, a1, a2, a3), row = (r(t_k),).

Any believed tissue model (law :func:`graspsim.controllers.core.laws.fldb_tissue_law`):
u = m nu + d x2 + F(x1, x2, z_hat), the model's force of :mod:`graspsim.tissues`, where z_hat,
the model's internal states (QLV's memory), is an open-loop observer carried in the law's
state: each sample, after the force is chosen, one RK4 step of the model's n-state plant from
the measured (y1, y2) and z_hat under the applied force gives the next z_hat. With the model
equal to the truth, no noise and one physics step per sample, that is the plant's own RK4
step, so z_hat is the tissue's z to round-off and the linearization is exact, as on the
exponential (``tests/test_belief.py`` checks T(s)). The exponential belief keeps the law above.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from graspsim.controllers.core import laws
from graspsim.controllers.core.base import CompiledLaw, Controller, register
from graspsim.controllers.core.lawparams import FLDBParams, FLDBTissueParams
from graspsim.errors import ConfigError, require_positive
from graspsim.tissues import dispatch


@dataclass(frozen=True)
class FLDBOptions:
    """Design of the deadbeat outer loop (Eq. 11)."""

    settling_time: float = 0.1
    """ts: desired settling time of a step response in [s] (Sec. V: 0.1 s)."""

    def __post_init__(self) -> None:
        require_positive("fldb.settling_time", self.settling_time)


def deadbeat_coefficients(settling_time: float) -> tuple[float, float, float]:
    """(a1 [1/s^2], a2 [1/s], a3 [1/s^2]) of Eq. 11 for settling time ``ts`` [s]."""
    require_positive("fldb.settling_time", settling_time)
    w = 4.82 / settling_time
    a1 = -(w**2)
    a2 = -1.82 * w
    return a1, a2, -a1


@register("fldb")
class FLDB(Controller):
    """Eq. 8 on the measured position and velocity (needs ``measurement = "position_velocity"``)."""

    has_compiled = True

    def __init__(self, *, options: FLDBOptions | None = None, settling_time: float | None = None):
        o = options or FLDBOptions()
        self.options = FLDBOptions(settling_time if settling_time is not None else o.settling_time)
        self._record = FLDBParams(*np.zeros(7))
        self._params = self._record.pack()
        self._state = np.zeros(1)
        self._kind, self._law = laws.FLDB, laws.fldb_law
        self._table = np.zeros((0, 1))

    @property
    def coefficients(self) -> tuple[float, float, float]:
        """(a1, a2, a3) of Eq. 11."""
        return deadbeat_coefficients(self.options.settling_time)

    def check(self, scenario) -> None:
        conv = scenario.conventions
        if conv.measurement != "position_velocity":
            raise ConfigError(
                "measurement",
                conv.measurement,
                'allowed: "position_velocity" for FLDB (Eq. 8 feeds back the measured velocity x2)',
            )
        if scenario.model_tissue is not None:
            dispatch.index_of(scenario.model_tissue)

    def reset(self, scenario) -> None:
        self.check(scenario)
        n = scenario.n_samples
        self._table = np.ascontiguousarray(scenario.reference_samples().x1r[:n, None])
        m, d, alpha, beta, peak = scenario.belief.as_array()  # the model, never the plant (presets)
        rec = scenario.model_tissue
        if rec is None:  # the exponential law: Eq. 8 as the paper writes it
            self._kind, self._law = laws.FLDB, laws.fldb_law
            a1, a2, a3 = self.coefficients
            self._record = FLDBParams(m=m, d=d, alpha=alpha, beta=beta, a1=a1, a2=a2, a3=a3)
            self._state = np.zeros(1)
        else:
            nx = 2 + rec.n_internal
            a1, a2, a3 = self.coefficients
            self._kind, self._law = laws.FLDB_TISSUE, laws.fldb_tissue_law
            self._record = FLDBTissueParams(m=m, d=d, a1=a1, a2=a2, a3=a3, peak_force=peak,
                                            dt=scenario.conventions.sample_period,
                                            model=dispatch.index_of(rec), nx=nx, tissue=rec.packed())
            self._state = np.zeros(rec.n_internal + 6 * nx)  # z_hat = 0: the tissue at rest
        self._params = self._record.pack()

    def act(self, k, t, y) -> float:
        return self._law(self._params, self._state, self._table[k], float(y[0]), float(y[1]))

    def compiled(self, k, t, y) -> CompiledLaw:
        return CompiledLaw(self._kind, self._record, self._state, self._table, self._table.shape[0])

    def info(self) -> dict:
        a1, a2, a3 = self.coefficients
        return {"name": self.name, **asdict(self.options), "a1": a1, "a2": a2, "a3": a3}
