"""Typed parameter records of the control laws, and their one layout for the compiled loop.

A controller gives the loop a law as a :class:`graspsim.controllers.core.base.CompiledLaw`: its kind
and one of the records below, by name (``PIDParams(kp=..., ki=...)``), never a bare array. The
compiled loop is numba code, which takes one array type for every law, so each record packs
itself (:meth:`LawParams.pack`) in the order of its fields, and the law functions of
:mod:`graspsim.controllers.core.laws` read the packed array through the record's offsets
(:meth:`LawParams.at`): ``params[PID_AT.kp]``. The field order is thus the layout, written once.

A record's scalar fields come first; the last field may be an array (an estimator's own packed
arrays, a tissue model's packed values), read from its offset to the end.
"""

from __future__ import annotations

from collections import namedtuple
from dataclasses import dataclass, field, fields
from typing import ClassVar

import numpy as np


@dataclass(frozen=True)
class LawParams:
    """Base of every law's parameter record (a frozen dataclass of floats, the last field may be an array)."""

    ARRAY_FIELD: ClassVar[str | None] = None
    """The name of the trailing array field, or None."""

    def __post_init__(self) -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            if f.name == self.ARRAY_FIELD:
                object.__setattr__(self, f.name, np.ascontiguousarray(np.asarray(v, dtype=float).ravel()))
            else:
                try:
                    object.__setattr__(self, f.name, float(v))
                except (TypeError, ValueError):
                    raise TypeError(f"{type(self).__name__}.{f.name} = {v!r}: allowed: a number") from None

    def pack(self) -> np.ndarray:
        """The record as the float64 array of the compiled loop, in field order (never empty)."""
        parts = [np.atleast_1d(getattr(self, f.name)) for f in fields(self)]
        if not parts:
            return np.zeros(1)
        return np.ascontiguousarray(np.concatenate(parts), dtype=float)

    @classmethod
    def at(cls):
        """The offset of every field in :meth:`pack`'s array, as a namedtuple (a numba constant)."""
        names = [f.name for f in fields(cls)]
        if cls.ARRAY_FIELD is not None and names[-1] != cls.ARRAY_FIELD:
            raise TypeError(f"{cls.__name__}: the array field {cls.ARRAY_FIELD!r} must come last")
        return namedtuple(cls.__name__ + "At", names or ["none"])(*range(max(len(names), 1)))

    def __eq__(self, other) -> bool:
        return type(other) is type(self) and np.array_equal(self.pack(), other.pack())

    __hash__ = None


@dataclass(frozen=True, eq=False)
class TableParams(LawParams):
    """``TABLE``: u_k = table[k, 0], no parameters."""


@dataclass(frozen=True, eq=False)
class PIDParams(LawParams):
    """``PID`` (:mod:`graspsim.controllers.feedback.pid`)."""

    kp: float
    """Proportional gain [N/m]."""
    ki: float
    """Integral gain [N/(m s)]."""
    kd: float
    """Derivative gain [N s/m]."""
    dt: float
    """Sample period [s]."""
    derivative_mode: float
    """0: the error's derivative from the measured velocity; 1: backward difference of y1."""
    filter_alpha: float
    """Pole of the first-order derivative filter, exp(-dt / tau); 0 is no filter."""
    anti_windup: float
    """1: conditional integration while saturated; 0: none."""
    u_max: float
    """The actuator limit [N] that anti-windup compares with."""
    inv_dt: float
    """1 / dt [1/s]."""


@dataclass(frozen=True, eq=False)
class FLDBParams(LawParams):
    """``FLDB``, Eq. 8 on the exponential model (:mod:`graspsim.controllers.feedback.fldb`)."""

    m: float
    """Modelled jaw mass [kg]."""
    d: float
    """Modelled damping [kg/s]."""
    alpha: float
    """Modelled alpha [N] (Eq. 2)."""
    beta: float
    """Modelled beta [1/m] (Eq. 2)."""
    a1: float
    """Deadbeat coefficient of x1 (Eq. 11) [1/s^2]."""
    a2: float
    """Deadbeat coefficient of x2 (Eq. 11) [1/s]."""
    a3: float
    """Deadbeat coefficient of r (Eq. 11) [1/s^2]."""


@dataclass(frozen=True, eq=False)
class FLDBTissueParams(LawParams):
    """``FLDB_TISSUE``: Eq. 8 on any believed tissue model, with its open-loop observer."""

    ARRAY_FIELD: ClassVar[str] = "tissue"
    m: float
    d: float
    a1: float
    a2: float
    a3: float
    peak_force: float
    """|u| <= this [N] in the observer's prediction (the actuator limit)."""
    dt: float
    """Sample period [s], the observer's RK4 step."""
    model: float
    """The model's index in :data:`graspsim.tissues.dispatch.INDEXED`."""
    nx: float
    """The model plant's state dimension, 2 + its internal states."""
    tissue: np.ndarray = field(default_factory=lambda: np.zeros(0))
    """The model's packed values (:meth:`graspsim.tissues.base.TissueRecord.packed`)."""


@dataclass(frozen=True, eq=False)
class FLDBAdaptiveParams(LawParams):
    """``FLDB_ADAPTIVE``: Eq. 8 with an online estimator's current (alpha, beta, d)."""

    ARRAY_FIELD: ClassVar[str] = "estimator"
    m: float
    a1: float
    a2: float
    a3: float
    state_feedback: float
    """1: feed back the estimator's (x1, x2); 0: the measurement."""
    estimator: np.ndarray = field(default_factory=lambda: np.zeros(0))
    """The estimator's packed parameters (:mod:`graspsim.controllers.estimation.identification`)."""


@dataclass(frozen=True, eq=False)
class EstimatorParams(LawParams):
    """``TABLE_EKF``, ``TABLE_EKF_TISSUE``, ``TABLE_IDENT``: the planned force while a filter runs.

    The filter's own packed parameters (:mod:`graspsim.controllers.estimation.state_ekf`,
    :mod:`graspsim.controllers.estimation.identification`), whose layouts those modules define.
    """

    ARRAY_FIELD: ClassVar[str] = "estimator"
    estimator: np.ndarray = field(default_factory=lambda: np.zeros(1))


@dataclass(frozen=True, eq=False)
class LinearPolicyParams(LawParams):
    """``LINEAR_POLICY``: u = peak clip(w . obs + b, -1, 1), held over each control period
    (:mod:`graspsim.controllers.policy.linear`)."""

    ARRAY_FIELD: ClassVar[str] = "weights"
    steps: float
    """M, samples per control period."""
    peak: float
    """The actuator's limit [N]: the output scale and the clip."""
    sx: float
    """Position scale of the observation [m]."""
    sv: float
    """Velocity scale [m/s]."""
    su: float
    """Force scale [N]."""
    n_obs: float
    """Entries of the observation."""
    weights: np.ndarray = field(default_factory=lambda: np.zeros(1))
    """(w_0..w_{n_obs-1}, b): the policy's weights and bias."""


TABLE_AT = TableParams.at()
PID_AT = PIDParams.at()
FLDB_AT = FLDBParams.at()
FLDB_TISSUE_AT = FLDBTissueParams.at()
FLDB_ADAPTIVE_AT = FLDBAdaptiveParams.at()
LINEAR_POLICY_AT = LinearPolicyParams.at()
