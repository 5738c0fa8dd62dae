"""FLDB (Sec. IV-B, Eq. 6-11): T(s) tracking, relative degree, paths, backends, paper J."""

from __future__ import annotations

from dataclasses import replace

import casadi as ca
import numpy as np
import pytest
import scipy.signal as signal

from graspsim.controllers.core.base import make
from graspsim.controllers.feedback.fldb import FLDB, deadbeat_coefficients
from graspsim.controllers.feedback.pid import PID
from graspsim.errors import ConfigError
from graspsim.params import TissueParams
from graspsim.presets import Conventions, Scenario
from graspsim.reference import ReferenceSpec
from graspsim.runner import run
from graspsim.tissues.exponential import casadi_dynamics, tissue_stiffness

EPS = np.finfo(float).eps
PAPER_J = {"fldb": 9.145e-5, "pid": 5.850e-4}  # Sec. V, no noise


def test_coefficients_of_eq_11():
    a1, a2, a3 = deadbeat_coefficients(0.1)
    assert a1 == pytest.approx(-(48.2**2))
    assert a2 == pytest.approx(-1.82 * 48.2)
    assert a3 == -a1
    assert FLDB().info()["settling_time"] == 0.1


def test_bad_settling_time_and_measurement_are_refused():
    with pytest.raises(ConfigError) as exc:
        FLDB(settling_time=0.0)
    assert exc.value.field == "fldb.settling_time"
    sc = Scenario(conventions=Conventions(sample_period=1e-3, measurement="position"))
    with pytest.raises(ConfigError) as exc:
        run(FLDB(), sc)
    assert exc.value.field == "measurement"


def _tracking_error(dt):
    """max |x1 - y_T| over the run, y_T = lsim of T(s) (Eq. 10) on r(t), and an a priori bound."""
    sc = Scenario(conventions=Conventions(sample_period=dt))
    r = run(FLDB(), sc)
    assert np.max(np.abs(r.u_applied)) < sc.tissue.peak_force  # unsaturated: Eq. 9 applies
    a1, a2, a3 = deadbeat_coefficients(0.1)
    _, y, _ = signal.lsim(signal.lti([a3], [1.0, -a2, -a1]), r.x_ref[:, 0], r.t)
    err = np.max(np.abs(r.x[:, 0] - y))
    # Over a period the law is held: y'' = a1 x1 + a2 x2 + a3 r + w with
    # w = a1 (e_k - e(t)) + a2 (x2_k - x2(t)) - [d (x2(t) - x2_k) + F(x1(t)) - F(x1_k)] / m,
    # e = x1 - r (a3 = -a1). So |w| <= dt C, C = |a1| max|e'| + (|a2| + d/m) max|x2'|
    # + max(F' |x2|)/m, and |x1 - y_T| <= ||h_w||_1 max|w|, h_w the impulse response of
    # 1/(s^2 - a2 s - a1).
    m, d, alpha, beta, _ = sc.tissue.as_array()
    x1, x2 = r.x[:, 0], r.x[:, 1]
    acc = np.gradient(x2, r.t)
    C = (
        abs(a1) * np.max(np.abs(x2 - r.x_ref[:, 1]))
        + (abs(a2) + d / m) * np.max(np.abs(acc))
        + np.max(tissue_stiffness(x1, alpha, beta) * np.abs(x2)) / m
    )
    ti = np.linspace(0.0, 1.0, 100001)
    _, hw = signal.impulse(signal.lti([1.0], [1.0, -a2, -a1]), T=ti)
    l1 = np.trapezoid(np.abs(hw), ti)
    return err, l1 * C * dt


def test_closed_loop_is_T_of_s_up_to_the_hold_error():
    """Eq. 9-10: without noise or saturation the position is T(s) r to O(dt).

    Two checks: the error is below the a priori bound ||h_w||_1 dt C (see
    ``_tracking_error``), and it is first order: doubling dt doubles it, to 2 +- 0.1
    (the O(dt^2) remainder is ~ |pole| dt = 48 x 2e-4 ~ 1 % of the O(dt) term).
    """
    e1, b1 = _tracking_error(1e-4)
    e2, b2 = _tracking_error(2e-4)
    print(f"\nFLDB vs T(s): dt=1e-4 {e1:.3e} m (bound {b1:.3e}), dt=2e-4 {e2:.3e} m (bound {b2:.3e})")
    assert e1 <= b1 and e2 <= b2
    assert 1.9 < e2 / e1 < 2.1
    assert e1 < 1e-6  # 1 um on a 46 mm hold


def test_relative_degree_two_with_casadi():
    """h = x1: L_g h = 0 and L_g L_f h = 1/m (symbolic, on the plant's CasADi dynamics);
    and Eq. 6 gives y'' = v exactly (L_f^2 h + L_g L_f h u = v)."""
    tis = TissueParams()
    f = casadi_dynamics(tis)
    x = ca.SX.sym("x", 2)
    u = ca.SX.sym("u")
    v = ca.SX.sym("v")
    xdot = f(x, u)
    drift = ca.substitute(xdot, u, 0)
    g = ca.jacobian(xdot, u)
    h = x[0]
    dh = ca.jacobian(h, x)
    lgh = ca.mtimes(dh, g)
    lfh = ca.mtimes(dh, drift)
    dlfh = ca.jacobian(lfh, x)
    lglfh = ca.mtimes(dlfh, g)
    lf2h = ca.mtimes(dlfh, drift)
    m, d, alpha, beta = tis.mass, tis.damping, tis.alpha, tis.beta
    u_lin = m * v + d * x[1] + alpha * ca.exp(beta * x[0]) - alpha  # Eq. 6
    ydd = ca.substitute(lf2h + lglfh * u, u, u_lin)
    fn = ca.Function("lie", [x, v], [lgh, lglfh, ydd - v])
    assert ca.depends_on(lgh, x) is False and float(ca.evalf(lgh)) == 0.0
    assert ca.depends_on(lglfh, x) is False and float(ca.evalf(lglfh)) == pytest.approx(1 / m, rel=1e-15)
    rng = np.random.default_rng(0)
    for _ in range(20):
        xs = rng.uniform([-0.01, -0.2], [0.08, 0.2])
        vs = rng.uniform(-50, 50)
        a, b, c = (float(z) for z in fn(xs, vs))
        assert a == 0.0 and b == pytest.approx(0.5, rel=1e-15)
        # y'' - v: cancellation of terms of size alpha e^{beta x1} / m <= 50 N / 2 kg
        assert abs(c) < 100 * EPS * (alpha * np.exp(beta * xs[0]) / m + abs(vs))


NOISY = Scenario(conventions=Conventions(sample_period=1e-3)).with_noise(5.0, 5.0, seed=11)


def test_plain_and_compiled_paths_agree():
    """Same fldb_law on the same arrays; numba's exp and FMA contraction differ from numpy's
    at round-off: 1e-12 relative (the deadbeat loop is contracting, nothing accumulates)."""
    a = run(FLDB(), NOISY, fast=True)
    b = run(FLDB(), NOISY, fast=False)
    assert np.max(np.abs(a.x - b.x)) <= 1e-12 * np.max(np.abs(a.x))
    assert np.max(np.abs(a.u_cmd - b.u_cmd)) <= 1e-12 * np.max(np.abs(a.u_cmd))
    assert a.cost.total == pytest.approx(b.cost.total, rel=1e-12)


def test_ode_and_mujoco_agree():
    """Same RK4 on both backends: within 10 x steps x eps x |x| (10 s at 1 ms)."""
    sc = replace(NOISY, reference_spec=ReferenceSpec(t_final=10.0))
    a = run(FLDB(), sc, backend="ode")
    b = run(FLDB(), sc, backend="mujoco")
    assert np.max(np.abs(a.x - b.x)) <= 10 * sc.n_samples * EPS * np.max(np.abs(a.x))
    assert a.cost.total == pytest.approx(b.cost.total, rel=1e-9)


def test_noise_free_paper_costs_order_fldb_below_pid():
    """Paper preset (20 s, 0.1 ms, ODE), no noise: FLDB < PID, as in Sec. V.

    The ratios to the paper's numbers are printed; they are also held within a factor
    1.5, a loose guard (the paper leaves the period and cost conventions open, see
    :mod:`graspsim.presets`), to catch a wrong law rather than to reproduce the digits.
    """
    sc = Scenario()
    j = {name: run(make(name), sc, backend="ode").cost.total for name in ("fldb", "pid")}
    for name, val in j.items():
        print(f"\n{name}: J = {val:.4e} (paper {PAPER_J[name]:.3e}, ratio {val / PAPER_J[name]:.3f})")
    assert j["fldb"] < j["pid"]
    for name, val in j.items():
        assert 1 / 1.5 < val / PAPER_J[name] < 1.5
    assert isinstance(make("pid"), PID)
