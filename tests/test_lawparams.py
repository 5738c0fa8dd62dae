"""Typed law records: one layout, written by the record's fields, read by the laws."""

from __future__ import annotations

import math
from dataclasses import fields

import numpy as np
import pytest

from graspsim.controllers.core import laws
from graspsim.controllers.core.base import CompiledLaw
from graspsim.controllers.core.lawparams import (
    EstimatorParams,
    FLDBAdaptiveParams,
    FLDBParams,
    FLDBTissueParams,
    LawParams,
    PIDParams,
    TableParams,
)

RECORDS = sorted({v[2] for v in laws.LAWS.values()}, key=lambda c: c.__name__)


def _distinct(cls):
    """A record of ``cls`` whose every value differs (scalars 1, 2, ...; the array field 100, 101, 102)."""
    kw = {}
    for i, f in enumerate(fields(cls)):
        kw[f.name] = np.array([100.0, 101.0, 102.0]) if f.name == cls.ARRAY_FIELD else float(i + 1)
    return cls(**kw)


@pytest.mark.parametrize("cls", RECORDS, ids=lambda c: c.__name__)
def test_every_field_reads_back_at_its_offset(cls):
    rec = _distinct(cls)
    packed, at = rec.pack(), cls.at()
    assert packed.dtype == np.float64 and packed.flags.c_contiguous and packed.size >= 1
    for f in fields(cls):
        i = getattr(at, f.name)
        if f.name == cls.ARRAY_FIELD:
            np.testing.assert_array_equal(packed[i:], getattr(rec, f.name))
        else:
            assert packed[i] == getattr(rec, f.name)


def test_every_law_kind_names_its_record_and_function():
    assert set(laws.LAWS) == set(laws.KINDS) == set(range(len(laws.LAWS)))
    for kind, (name, fn, cls) in laws.LAWS.items():
        assert getattr(laws, name) == kind and callable(fn) and issubclass(cls, LawParams)
        assert name in laws.ALLOWED_KINDS


def test_fldb_law_reads_eq8_from_its_record():
    """Eq. 8 by hand, u = m (a1 x1 + a2 x2 + a3 r) + d x2 + alpha (exp(beta x1) - 1), against the law
    fed the packed record: a field read at the wrong offset changes u (every value differs)."""
    rec = FLDBParams(m=2.0, d=0.5, alpha=25.0, beta=15.0, a1=-300.0, a2=-40.0, a3=310.0)
    x1, x2, r = 0.01, 0.02, 0.015
    want = 2.0 * (-300.0 * x1 - 40.0 * x2 + 310.0 * r) + 0.5 * x2 + 25.0 * math.expm1(15.0 * x1)
    u = laws.evaluate(laws.FLDB, rec.pack(), np.zeros(1), np.array([r]), x1, x2)
    assert u == pytest.approx(want, rel=1e-14)  # one expm1 against exp - 1: round-off


def test_pid_law_reads_its_gains_by_name():
    """First sample, velocity derivative, no filter: u = kp e + kd (x2r - y2) (the integral starts at 0)."""
    rec = PIDParams(kp=500.0, ki=70.0, kd=9.0, dt=1e-4, derivative_mode=0.0, filter_alpha=0.0,
                    anti_windup=1.0, u_max=50.0, inv_dt=1e4)
    u = laws.evaluate(laws.PID, rec.pack(), np.zeros(4), np.array([0.02, 0.1]), 0.01, 0.05)
    assert u == pytest.approx(500.0 * 0.01 + 9.0 * 0.05, rel=1e-15)


def test_compiled_law_refuses_a_bare_array_or_another_kinds_record():
    table = np.zeros((3, 1))
    with pytest.raises(TypeError, match="not a bare array"):
        CompiledLaw(laws.FLDB, np.zeros(7), np.zeros(1), table, 3)
    with pytest.raises(TypeError, match="allowed: FLDBParams"):
        CompiledLaw(laws.FLDB, TableParams(), np.zeros(1), table, 3)
    law = CompiledLaw(laws.TABLE_EKF, EstimatorParams(np.arange(4.0)), np.zeros(5), table, 3)
    np.testing.assert_array_equal(law.packed, np.arange(4.0))


def test_a_record_field_must_be_a_number():
    with pytest.raises(TypeError, match="FLDBParams.alpha"):
        FLDBParams(m=2.0, d=0.5, alpha="stiff", beta=15.0, a1=0, a2=0, a3=0)


@pytest.mark.parametrize("cls", [FLDBTissueParams, FLDBAdaptiveParams, EstimatorParams])
def test_the_array_field_comes_last(cls):
    assert [f.name for f in fields(cls)][-1] == cls.ARRAY_FIELD
