"""Typed layouts of the online estimators' flat arrays: the parameter records and the state offsets.

An estimator runs inside the compiled loop on two float64 arrays, its parameters and its state
(:mod:`graspsim.controllers.estimation.identification`). Their layouts are written once, here and in
each estimator's record: the parameters are a :class:`~graspsim.controllers.core.lawparams.LawParams`
record (packed in field order, read through its offsets, ``ep[AT.q_w]``), and the state is a
:func:`layout` of named blocks (``s[STATE.P + i * n + j]``). No offset is counted by hand.
"""

from __future__ import annotations

from collections import namedtuple
from dataclasses import dataclass

from graspsim.controllers.core.lawparams import LawParams


def layout(name: str, **sizes: int):
    """Named blocks of the given sizes laid end to end: a namedtuple of their offsets and the
    total ``size`` (a numba constant, as the records' offsets)."""
    offsets, at = [], 0
    for n in sizes.values():
        offsets.append(at)
        at += int(n)
    return namedtuple(name, [*sizes, "size"])(*offsets, at)


@dataclass(frozen=True, eq=False)
class EstimatorHead(LawParams):
    """The head of every estimator's parameters: what the dispatch and the reports read."""

    kind: float
    """Which estimator (``identification.KIND_EKF``, ``KIND_RLS``)."""
    m: float
    """The model's jaw mass [kg] (weighed, not estimated)."""
    d: float
    """The model's damping [kg/s] (used where d is not estimated)."""
    dt: float
    """Sample period [s]."""
    peak_force: float
    """The actuator's limit [N]: the command is clipped to it, as the plant does."""
    alpha0: float
    """The model's alpha [N]: the prior mean."""
    beta0: float
    """The model's beta [1/m]: the prior mean."""
    n_params: float
    """Parameters estimated: 2 (alpha, beta) or 3 (with d)."""


HEAD_AT = EstimatorHead.at()
"""Offsets of the head in every estimator's parameters."""
