"""The extended Kalman filter of graspsim.controllers.estimation.state_ekf: on the position, and with the velocity."""

from __future__ import annotations

import numpy as np
import pytest

from graspsim.controllers import make
from graspsim.controllers.core import laws
from graspsim.controllers.estimation.state_ekf import EKFSettings, ExtendedKalmanFilter, ekf_predict, initial_state
from graspsim.errors import ConfigError
from graspsim.integrator import rk4_step
from graspsim.presets import Scenario
from graspsim.reference import ReferenceSpec
from graspsim.runner import run

SHORT = ReferenceSpec(hold_start=0.5, hold_end=1.5, ramp_down_end=2.0, corner_width=0.15, t_final=3.0)


@pytest.fixture(scope="module")
def noisy_run():
    """The open loop at 0.1 ms under 2 % input and 5 % output noise (30 000 samples)."""
    sc = Scenario(reference_spec=SHORT).with_noise(2.0, 5.0, seed=11)
    return sc, run(make("olopt"), sc)


def test_estimate_error_is_far_below_measurement_noise_and_covered(noisy_run):
    """Error well under sigma_p = 3.66 mm, and inside the filter's own 3-sigma on >= 95 % of samples.

    A consistent filter puts 99.7 % of Gaussian errors inside 3 sigma; the linearisation
    and the force limit make it only approximately Gaussian, so we ask for 95 %.
    Measured: RMS x1 error 0.11 mm (33x below sigma_p), 3-sigma coverage 99.9 % and 99.9 %.
    """
    sc, r = noisy_run
    ekf = ExtendedKalmanFilter(sc)
    xs, Ps = ekf.filter(r.y[:, 0], r.u_cmd)
    err = xs - r.x[:-1]
    sigma_p = 0.05 * sc.tissue.max_position
    rms = np.sqrt(np.mean(err**2, axis=0))
    assert rms[0] < sigma_p / 20
    meas_rms = np.sqrt(np.mean((r.y[:, 0] - r.x[:-1, 0]) ** 2))
    assert rms[0] < meas_rms / 20
    for i in range(2):
        cover = np.mean(np.abs(err[:, i]) <= 3.0 * np.sqrt(Ps[:, i, i]))
        assert cover >= 0.95, (i, cover)


def test_step_api_equals_record_filter(noisy_run):
    """update(y, u) sample by sample gives the same estimates as filter() (same functions)."""
    sc, r = noisy_run
    a = ExtendedKalmanFilter(sc)
    xs, _ = a.filter(r.y[:2000, 0], r.u_cmd[:2000])
    b = ExtendedKalmanFilter(sc)
    b.reset((0.0, 0.0))
    ys = np.array([b.update(r.y[k, 0], r.u_cmd[k]) for k in range(2000)])
    np.testing.assert_allclose(ys, xs, rtol=0, atol=1e-15)


def test_transition_jacobian_matches_finite_differences():
    """The covariance propagation's F = I + A dt + (A dt)^2/2 is the Jacobian of the RK4 step.

    F freezes the stiffness k(x1) over the step; the true Jacobian sees it change by
    beta k x2 dt, a term beta (k/m) |x2| dt^2 / 2 in F (5.1e-7 at x1 = 40 mm, x2 = -20 mm/s,
    dt = 0.1 ms; measured 5.4e-7), so F F^T matches J J^T to twice that.
    """
    sc = Scenario()
    m, d, a, b, _ = sc.tissue.as_array()
    dt = 1e-4
    params = np.array([m, d, a, b, dt, 0.0, 1.0, 50.0])
    x = np.array([0.04, -0.02])
    eps = 1e-7
    J = np.zeros((2, 2))
    for i in range(2):
        dx = np.zeros(2)
        dx[i] = eps
        p = np.array(rk4_step(*(x + dx), 10.0, dt, m, d, a, b))
        q = np.array(rk4_step(*(x - dx), 10.0, dt, m, d, a, b))
        J[:, i] = (p - q) / (2 * eps)
    # propagate P = e_i e_j^T pieces: P' = F P F^T -> with P = I, P' = F F^T
    s = np.array([x[0], x[1], 1.0, 0.0, 0.0, 1.0, 0.0, 0.0])
    ekf_predict(params, s, 10.0)
    FFt = s[2:6].reshape(2, 2)
    k = a * b * np.exp(b * x[0])
    bound = b * k / m * abs(x[1]) * dt**2 / 2
    np.testing.assert_allclose(FFt, J @ J.T, rtol=0, atol=2.0 * bound)


def test_noise_free_estimate_tracks_the_true_state():
    """Without noise the filter (same model, same RK4) follows the plant to ~1e-9 m."""
    sc = Scenario(reference_spec=SHORT)
    r = run(make("olopt"), sc)
    xs, _ = ExtendedKalmanFilter(sc).filter(r.y[:, 0], r.u_cmd)
    assert np.abs(xs[:, 0] - r.x[:-1, 0]).max() < 1e-9
    assert np.abs(xs[:, 1] - r.x[:-1, 1]).max() < 1e-7


def test_compiled_law_runs_the_same_filter(noisy_run):
    """The compiled loop's TABLE_EKF law applies the table and advances the very filter of the Python class.

    The ODE loop of :mod:`graspsim.fastloop` (numba) runs 2000 samples under the run's noise;
    the Python filter is fed the measurements and commands that loop recorded. Both call the
    same ekf_correct/ekf_predict (compiled once, plain once): equal to round-off, 1e-12
    relative (a few ulps of the ~1e-1..1e-10 entries; measured: exactly equal).
    """
    from graspsim.fastloop import OK, segment_for
    from graspsim.plants import make_plant

    sc, r = noisy_run
    ekf = ExtendedKalmanFilter(sc)
    state = initial_state(ekf.settings)
    n = 2000
    table = np.ascontiguousarray(r.u_cmd[:n, None])
    plant = make_plant("ode", sc)
    plant.reset((0.0, 0.0))
    kind, plant_tuple, x = plant.compiled_step()
    assert kind == "ode"
    xs, ys, us, uas = np.zeros((n + 1, 2)), np.zeros((n, 2)), np.zeros(n), np.zeros(n)
    segment = segment_for(kind, plant, law=laws.TABLE_EKF)
    status = segment(laws.TABLE_EKF, ekf.params, state, table, 0, n, x, r.noise.input[:n],
                     r.noise.position[:n], r.noise.velocity[:n], True, 1.0, plant_tuple, xs, ys, us, uas)
    assert status == OK  # ran to the end
    np.testing.assert_array_equal(us, table[:, 0])  # the law applied the table
    # the plant saw the same forces as in the run, so the same states and measurements
    np.testing.assert_allclose(xs, r.x[: n + 1], rtol=0, atol=1e-15)
    for k in range(n):
        ekf.update(ys[k, 0], us[k], ys[k, 1])
    assert not np.array_equal(state, initial_state(ekf.settings))  # the compiled filter moved
    np.testing.assert_allclose(state, ekf.state, rtol=1e-12, atol=0)


def test_settings_are_validated():
    with pytest.raises(ConfigError, match="ekf.input_std"):
        EKFSettings(input_std=-1.0)
    with pytest.raises(ConfigError, match="ekf.min_position_std"):
        EKFSettings(min_position_std=0.0)


def test_the_velocity_measurement_makes_the_estimate_better(noisy_run):
    """More information cannot make a Kalman filter's posterior wider: with the measured velocity the
    variance of every component is at most the position-only filter's at every sample (1e-12
    relative slack for round-off; the linearisation points differ only by the better estimate),
    and the true errors shrink with it (measured: velocity RMS error 2.3x smaller)."""
    sc, r = noisy_run
    assert sc.conventions.measurement == "position_velocity"
    xp, Pp = ExtendedKalmanFilter(sc, EKFSettings(use_velocity=False)).filter(r.y[:, 0], r.u_cmd)
    xv, Pv = ExtendedKalmanFilter(sc).filter(r.y[:, 0], r.u_cmd, r.y[:, 1])  # the default: use it
    for i in range(2):
        assert np.all(Pv[:, i, i] <= Pp[:, i, i] * (1 + 1e-12))
    rms = [np.sqrt(np.mean((x - r.x[:-1]) ** 2, axis=0)) for x in (xp, xv)]
    assert rms[1][1] < 0.8 * rms[0][1], rms
    assert rms[1][0] <= rms[0][0] * 1.05, rms  # the position, already well filtered, is no worse


def test_the_joint_ekf_with_learning_off_is_the_state_ekf(noisy_run):
    """The joint EKF of (x1, x2, ln alpha, ln beta) with zero prior covariance and random walk of the
    parameters never moves them (their gain is exactly zero), and its state part is this filter
    with the velocity: the same transition, process noise, RK4 mean and sequential scalar updates.
    The parameters enter as exp(ln alpha), 1 ulp from alpha, so the two agree to round-off:
    1e-9 of each component's scale over 30 000 samples (measured ~1e-13)."""
    from graspsim.controllers.estimation.identification import JointEKFSettings, OnlineEstimator

    sc, r = noisy_run
    ekf = ExtendedKalmanFilter(sc)
    joint = OnlineEstimator("joint_ekf", sc, ekf=JointEKFSettings(learn=False))
    xs_a, xs_b, P_a, P_b = [], [], [], []
    for k in range(len(r.u_cmd)):
        xs_a.append(ekf.update(r.y[k, 0], r.u_cmd[k], r.y[k, 1]))
        P_a.append(ekf.covariance)
        joint.correct(r.y[k, 0], r.y[k, 1])
        xs_b.append(joint.state[:2].copy())
        joint.predict(r.u_cmd[k])
        P_b.append(joint.log_covariance[:2, :2])  # both after the prediction
    # never moved: exp(ln alpha) is alpha to an ulp or two
    np.testing.assert_allclose(joint.parameters, (sc.belief.alpha, sc.belief.beta, sc.belief.damping),
                               rtol=1e-15, atol=0)
    np.testing.assert_array_equal(joint.log_covariance[2:, :], 0.0)
    for a, b in ((np.array(xs_a), np.array(xs_b)), (np.array(P_a), np.array(P_b))):
        scale = np.max(np.abs(a), axis=0)
        assert np.all(np.abs(a - b) <= 1e-9 * scale)


# ------------------------------------------------------------------ one name space of estimators



@pytest.mark.parametrize("name", ["mpc", "mpc_fast", "mpc_rti", "mpc-robust", "fldb-adaptive"])
def test_every_controller_takes_its_estimator_from_the_one_registry(name):
    """Each name the registry accepts for a controller constructs; every other registered name
    is refused with the names it does accept; an unknown name lists the whole registry."""
    from graspsim.controllers.estimation.registry import ACCEPTED, ESTIMATORS

    family = "mpc" if name.startswith("mpc") and name != "mpc-robust" else name
    accepted, _ = ACCEPTED[family]
    for est in ESTIMATORS:
        if est in accepted:
            assert make(name, estimator=est).estimator == est
        else:
            with pytest.raises(ConfigError, match=f"allowed for {family}: " + ", ".join(accepted)):
                make(name, estimator=est)
    with pytest.raises(ConfigError, match="got 'kalman'; allowed: one of " + ", ".join(ESTIMATORS)):
        make(name, estimator="kalman")


def test_the_docs_table_of_estimators_is_the_registry():
    """The explanation page's two tables list exactly the registry's names and, per controller,
    the names it accepts (the docs are written by hand; this keeps them true)."""
    import pathlib
    import re

    from graspsim.controllers.estimation.registry import ACCEPTED, ESTIMATORS

    page = (pathlib.Path(__file__).parents[1] / "docs" / "explanation" / "estimation.md").read_text()
    names = re.findall(r"^\| `(\w+)` \| ", page, flags=re.M)  # rows of a single-word name
    assert names == list(ESTIMATORS)
    for family, (accepted, _) in ACCEPTED.items():
        row = re.search(rf"^\| `{re.escape(family)}`[^|]*\| (.+) \|$", page, flags=re.M)
        assert row is not None, family
        assert re.findall(r"`(\w+)`", row.group(1)) == list(accepted), (family, row.group(1))
