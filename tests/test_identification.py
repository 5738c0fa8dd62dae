"""Online identification: the joint EKF, the grid RLS and fldb-adaptive.

Truths we did not write: convergence to the plant's parameters, the chi-square law of the
EKF's normalised estimation error, the curve alpha (e^{beta p0} - 1) = F0 of the hold, the
probe's cost from the closed loop's frequency response, and fldb's J with the model known.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from graspsim.cli import main
from graspsim.controllers import make
from graspsim.controllers.estimation.common import noise_levels
from graspsim.controllers.estimation.grid_rls import POINT, STATE, rls_correct, rls_predict
from graspsim.controllers.estimation.identification import (
    JointEKFSettings,
    RLSSettings,
    estimator_arrays,
    log_covariances,
    replay,
)
from graspsim.controllers.estimation.probe import ProbeSettings
from graspsim.controllers.feedback.fldb import deadbeat_coefficients
from graspsim.errors import ConfigError
from graspsim.params import TissueParams
from graspsim.presets import Scenario
from graspsim.reference import ReferenceSpec
from graspsim.runner import run

SHORT = ReferenceSpec(hold_start=0.5, hold_end=1.0, ramp_down_end=1.5, corner_width=0.1, t_final=2.0)
LONG_HOLD = ReferenceSpec(hold_start=0.5, hold_end=4.5, ramp_down_end=5.0, corner_width=0.1, t_final=5.0)
TRUTH = TissueParams(alpha=60.0, beta=15.0)
MODEL = TissueParams(alpha=25.0, beta=10.0)


def _replay(ctrl, r, **kw):
    ep, s0 = ctrl.estimator_arrays
    return ep, replay(ep, s0, r.y, r.u_cmd, **kw)


def test_ekf_noise_free_with_excitation_converges_to_the_truth():
    """From alpha 25 N, beta 10 1/m (truth 60, 15), with a 2-mm, 2-Hz probe on the hold's reference.

    The truth is constant, so the parameters' random walk is set small (1e-4 per sqrt(s); the
    default 0.01 holds the stationary sigma near 6 %). Tolerance from the filter itself: the
    error of ln alpha and ln beta within 3 of its own final sigma, and that sigma below 1 % (so
    this is a 3 % test at worst, not a vacuous one; measured: error 2e-5, sigma 1.1e-3).
    """
    sc = Scenario(reference_spec=SHORT, tissue=TRUTH, model=MODEL)
    ctrl = make(
        "fldb-adaptive",
        ekf=JointEKFSettings(walk_std=(1e-4, 1e-4, 1e-4)),
        probe=ProbeSettings(signal="reference", amplitude=2e-3, frequency=2.0, taper=0.1),
    )
    r = run(ctrl, sc)
    e = r.controller_info["estimates"]
    for name, true in (("alpha", TRUTH.alpha), ("beta", TRUTH.beta)):
        err = abs(math.log(e[name] / true))
        sig = e["log_sigma"][name]
        assert sig < 0.01, (name, sig)
        assert err <= 3 * sig, (name, err, sig)


def test_rls_noise_free_converges_within_the_grid_resolution():
    """The grid RLS without forgetting, from the same wrong model, on the same probed grasp.

    Tolerance from its settings: |ln beta_hat - ln beta| <= h/2, h the grid's step in ln beta
    (picking the nearest grid point guarantees that; the parabola only refines it), and alpha
    within kappa h/2, kappa = d ln alpha / d ln beta along the hold's curve
    alpha (e^{beta p0} - 1) = F0, i.e. beta p0 e^{beta p0} / (e^{beta p0} - 1).
    """
    sc = Scenario(reference_spec=SHORT, tissue=TRUTH, model=MODEL)
    rls = RLSSettings(forgetting=1.0, grid_points=65)
    ctrl = make("fldb-adaptive", estimator="rls", rls=rls,
                probe=ProbeSettings(signal="reference", amplitude=2e-3, frequency=2.0, taper=0.1))
    r = run(ctrl, sc)
    e = r.controller_info["estimates"]
    h = math.log(rls.beta_grid[1] / rls.beta_grid[0]) / (rls.grid_points - 1)
    x = TRUTH.beta * sc.reference_samples().x1r[int(0.75 / sc.conventions.sample_period)]  # beta p0, mid-hold
    kappa = x * math.exp(x) / math.expm1(x)
    assert abs(math.log(e["beta"] / TRUTH.beta)) <= h / 2
    assert abs(math.log(e["alpha"] / TRUTH.alpha)) <= kappa * h / 2


@pytest.mark.parametrize("estimator", ["joint_ekf", "rls"])
def test_the_hold_observes_only_the_force_at_the_held_position(estimator):
    """A 4-s hold at 1 %/1 % noise, model = truth: alpha and beta slide along alpha (e^{beta p0} - 1) = F0.

    At the end of the hold the (alpha, beta) correlation is below -0.95 and the estimate's force
    at p0 is known far better than alpha: sigma(F0)/F0 <= sigma(alpha)/alpha / 5. For the EKF
    also the large eigenvector of the (ln alpha, ln beta) block lies along the curve's tangent
    (1, -1/kappa) to |cos| >= 0.99. The estimated F0 is within 1 % of the truth throughout the
    last second of the hold.
    """
    sc = Scenario(reference_spec=LONG_HOLD).with_noise(1.0, 1.0, seed=4)
    opts = {"estimator": estimator}
    if estimator == "rls":
        opts["rls"] = RLSSettings(forgetting=0.999)  # 1-s memory: the ramp is forgotten in the hold
    ctrl = make("fldb-adaptive", **opts)
    r = run(ctrl, sc)
    ep, rep = _replay(ctrl, r, keep_state=estimator == "joint_ekf")
    p0 = sc.reference_samples().x1r[int(2.5e4)]
    x = sc.tissue.beta * p0
    kappa = x * math.exp(x) / math.expm1(x)
    k_end = int(4.4 / sc.conventions.sample_period)
    a, b, _ = rep["estimate"][k_end]
    C = rep["covariance"][k_end]
    corr = C[0, 1] / math.sqrt(C[0, 0] * C[1, 1])
    assert corr < -0.95, corr
    # ln F0 = ln alpha + ln(e^{beta p0} - 1): gradient (1/alpha, kappa/beta) in (alpha, beta)
    g = np.array([1.0 / a, kappa / b])
    rel_f0 = math.sqrt(g @ C[:2, :2] @ g)
    assert rel_f0 <= math.sqrt(C[0, 0]) / a / 5, (rel_f0, math.sqrt(C[0, 0]) / a)
    ks = slice(int(3.4 / sc.conventions.sample_period), k_end)
    est = rep["estimate"][ks]
    f0_hat = est[:, 0] * np.expm1(est[:, 1] * p0)
    f0 = sc.tissue.alpha * math.expm1(x)
    assert np.max(np.abs(f0_hat / f0 - 1)) < 0.01
    if estimator == "joint_ekf":
        P = log_covariances(rep["raw"][k_end:k_end + 1], ep)[0][2:4, 2:4]
        _, V = np.linalg.eigh(P)
        tangent = np.array([1.0, -1.0 / kappa]) / math.hypot(1.0, 1.0 / kappa)
        assert abs(V[:, -1] @ tangent) >= 0.99


def test_ekf_nees_is_chi_square_over_20_seeds():
    _check_nees(20)


@pytest.mark.slow
def test_ekf_nees_is_chi_square_over_100_seeds():
    """The same over 100 seeds (the 95 % interval is then 4 +- 0.55; measured mean 3.7: the x1
    component is conservative in the hold, 0.6-0.7 of its chi-square mean, the others 0.9-1.1)."""
    _check_nees(100)


def _check_nees(M: int) -> None:
    """NEES of (x1, x2, ln alpha, ln beta) over 20 seeds stays inside its chi-square bounds.

    Each seed draws the truth from the filter's prior (ln alpha, ln beta around the liver's with
    std 0.1) and runs the feedforward (open loop) on a 2-s grasp at 1 %/1 % noise; the filter is
    told the true noise levels and a constant truth (no random walk). Averaged over M = 20 seeds,
    M times the NEES is chi-square with 4 M degrees of freedom, at every check time:

    * its two-sided 95 % interval holds at >= 75 % of 20 check times (95 % expected; the times
      are strongly correlated, the parameters' errors change slowly, so one fluctuation of the
      20-seed mean spans several consecutive checks: measured 75-80 %);
    * the mean over the check times lies in the same 95 % interval (its variance is at most a
      single time's; measured 3.4 against 4);
    * no check time exceeds the one-sided 99.9 % bound: over-confidence, an EKF's usual failure.
    """
    from scipy.stats import chi2

    s_prior = 0.1
    liver = TissueParams()
    checks = np.linspace(0.1, 2.0, 20, endpoint=False)
    nees = np.zeros((M, checks.size))
    for i in range(M):
        z = np.random.default_rng(1000 + i).standard_normal(2)
        truth = replace(liver, alpha=liver.alpha * math.exp(s_prior * z[0]), beta=liver.beta * math.exp(s_prior * z[1]))
        sc = Scenario(reference_spec=SHORT, tissue=truth, model=liver).with_noise(1.0, 1.0, seed=i)
        r = run(make("feedforward"), sc)
        st = JointEKFSettings(input_std=0.01 * truth.peak_force, position_std=0.01 * truth.max_position,
                              velocity_std=0.01 * truth.max_velocity, walk_std=(0.0, 0.0, 0.0),
                              initial_std=(1e-6, 1e-6, s_prior, s_prior, 0.7))
        ep, s0 = estimator_arrays("joint_ekf", sc, ekf=st)
        rep = replay(ep, s0, r.y, r.u_cmd, keep_state=True)
        ks = np.round(checks / sc.conventions.sample_period).astype(int)
        P = log_covariances(rep["raw"][ks], ep)
        zhat = rep["raw"][ks, :4]
        ztrue = np.column_stack([r.x[ks, 0], r.x[ks, 1], np.full(ks.size, math.log(truth.alpha)),
                                 np.full(ks.size, math.log(truth.beta))])
        e = zhat - ztrue
        nees[i] = np.einsum("ki,kij,kj->k", e, np.linalg.inv(P), e)
    mean = nees.mean(axis=0)
    lo, hi = chi2.ppf([0.025, 0.975], 4 * M) / M
    inside = np.mean((mean >= lo) & (mean <= hi))
    assert inside >= 0.75, (inside, mean, lo, hi)
    assert lo <= mean.mean() <= hi, (mean.mean(), lo, hi)
    assert np.all(mean <= chi2.ppf(0.999, 4 * M) / M), mean


def _j_bound(ad, fl, ep, rep, sc):
    """|J_adaptive - J_fldb| bound from the estimator's transient (see the test's docstring)."""
    m, d = sc.belief.mass, sc.belief.damping
    a1, a2, _ = deadbeat_coefficients(0.1)
    dt = sc.conventions.sample_period
    est = rep["estimate"]
    y1 = ad.y[:, 0]
    dF = est[:, 0] * np.expm1(est[:, 1] * y1) - sc.tissue.alpha * np.expm1(sc.tissue.beta * y1)
    nF = math.sqrt(np.sum(dF**2) * dt)
    k_max = float(np.max(sc.tissue.alpha * sc.tissue.beta * np.exp(sc.tissue.beta * ad.x[:, 0])))
    ne = nF / (m * abs(a1))
    nv = nF / (m * abs(a2))
    nu = nF * (3.0 + k_max / (m * abs(a1)) + d / (m * abs(a2)))
    w = sc.weights
    c = fl.cost
    rho = w.rho(sc.tissue)

    def term(q, J, n):
        return q * (2.0 * math.sqrt(J / q) * n + n * n) if q > 0 else 0.0

    return term(w.position, c.position, ne) + term(w.velocity, c.velocity, nv) + term(rho, c.control, nu)


@pytest.mark.parametrize("noise", [0.0, 5.0])
def test_fldb_adaptive_with_the_true_model_matches_fldb(noise):
    """Model = truth: fldb-adaptive's J is fldb's within a bound from the estimator's transient.

    The law differs from fldb's only by Delta F_k = F(y1; alpha_k, beta_k) - F(y1; alpha, beta),
    a force disturbance of the linear deadbeat loop (Eq. 10; second-order terms neglected).
    Its position and velocity responses are bounded in L2 by the loop's peak gains, 1/(m |a1|)
    and 1/(m |a2|) (zeta = 0.91 > 1/sqrt 2: no resonance), the command's by
    3 + k_max/(m |a1|) + d/(m |a2|); and ||a + b||^2 - ||a||^2 <= 2 ||a|| ||b|| + ||b||^2 per term
    of J. Delta F comes from replaying the estimator over the run. The bound must also be small
    (< 10 % of J): the estimator's transient itself is tested.
    """
    sc = Scenario(reference_spec=SHORT).with_noise(noise, noise, seed=3)
    ctrl = make("fldb-adaptive")
    ad = run(ctrl, sc)
    fl = run(make("fldb"), sc)
    ep, rep = _replay(ctrl, ad)
    bound = _j_bound(ad, fl, ep, rep, sc)
    assert abs(ad.cost.total - fl.cost.total) <= bound
    assert bound < 0.1 * fl.cost.total, (bound, fl.cost.total)


def test_replay_gives_the_estimates_the_law_had():
    """The replayed estimator ends where the law's in-loop estimator ended (same functions, same inputs)."""
    sc = Scenario(reference_spec=SHORT, tissue=TRUTH, model=MODEL).with_noise(5.0, 5.0, seed=2)
    ctrl = make("fldb-adaptive")
    r = run(ctrl, sc)
    _, rep = _replay(ctrl, r)
    e = r.controller_info["estimates"]
    # the law's state is after the last prediction, the replay's last row after the last
    # correction; a prediction leaves the parameters where they are (a random walk's mean).
    # Both are compiled, from the same inputs: equal to round-off (1e-12 relative)
    assert e["alpha"] == pytest.approx(rep["estimate"][-1, 0], rel=1e-12)
    assert e["beta"] == pytest.approx(rep["estimate"][-1, 1], rel=1e-12)


@pytest.mark.parametrize("estimator", ["joint_ekf", "rls"])
def test_fast_path_equals_plain_path(estimator, short):
    """Both estimators in the law, compiled and in Python: test_runner's round-off bound (1e-12 of scale)."""
    sc = replace(short, tissue=TRUTH, model=MODEL).with_noise(5.0, 5.0, seed=11)
    fast = run(make("fldb-adaptive", estimator=estimator), sc, fast=True)
    plain = run(make("fldb-adaptive", estimator=estimator), sc, fast=False)
    rel = 1e-12
    assert np.max(np.abs(fast.x - plain.x)) <= rel * np.max(np.abs(fast.x))
    assert np.max(np.abs(fast.u_cmd - plain.u_cmd)) <= rel * np.max(np.abs(fast.u_cmd))
    assert fast.cost.total == pytest.approx(plain.cost.total, rel=rel)


def test_probe_cost_is_the_closed_loops_response_to_it():
    """A 1-mm, 1-Hz probe on the reference over the hold costs (q1 + q2 w^2) |T(jw)|^2 int probe^2 dt.

    Noise-free, model = truth, so the loop is Eq. 10's T(s) = a3/(s^2 - a2 s - a1) and the jaw
    follows T * probe away from the task's reference; the control term adds rho |Z(jw) T|^2 int p^2,
    Z = k - m w^2 + j d w with k the stiffness at the hold; cross terms with fldb's own error
    (at the ramps' corners, the probe is faded in after them) are small: 5 % tolerance.
    """
    sc = Scenario()
    probe = ProbeSettings(signal="reference", amplitude=1e-3, frequency=1.0)
    base = run(make("fldb-adaptive"), sc)
    probed = run(make("fldb-adaptive", probe=probe), sc)
    a1, a2, a3 = deadbeat_coefficients(0.1)
    w = 2 * math.pi * probe.frequency
    T = a3 / (-(w**2) - a2 * 1j * w - a1)
    dt = sc.conventions.sample_period
    p = probe.samples(np.arange(sc.n_samples) * dt, sc.reference_spec)
    ip2 = float(np.sum(p**2) * dt)
    x0 = sc.reference_samples().x1r[int(5 / dt)]
    m, d, al, be, _ = sc.tissue.as_array()
    k = al * be * math.exp(be * x0)
    Z = k - m * w**2 + 1j * d * w
    wts = sc.weights
    expected = (wts.position + wts.velocity * w**2) * abs(T) ** 2 * ip2 + wts.rho(sc.tissue) * abs(Z * T) ** 2 * ip2
    assert probed.cost.total - base.cost.total == pytest.approx(expected, rel=0.05)


@pytest.mark.parametrize("argv, field", [
    (["--set", "rls.forgetting=1.5"], "rls.forgetting"),
    (["--set", "rls.forgetting=0"], "rls.forgetting"),
    (["--set", "ekf.initial_covariance=1,2,2,1"], "ekf.initial_covariance"),
    (["--set", "ekf.initial_std=1e-6,1e-6,0,0.7,0.7"], "ekf.initial_std"),
    (["--set", "rls.initial_covariance=-1"], "rls.initial_covariance"),
    (["--set", "estimator=nope"], "estimator"),
])
def test_bad_input_exits_2_with_one_line(argv, field, capsys, monkeypatch):
    """Each refusal is one line naming the option, before any run (the runner is never called)."""
    from graspsim import runner

    def no_run(*a, **k):
        raise AssertionError("a run started")

    monkeypatch.setattr(runner, "run", no_run)
    assert main(["run", "--controller", "fldb-adaptive", "--json", *argv]) == 2
    out = capsys.readouterr()
    lines = [ln for ln in out.err.splitlines() if ln.strip()]
    assert len(lines) == 1 and field in lines[0] and "allowed" in lines[0], out.err
    assert out.out == ""


def test_settings_refuse_bad_values_directly():
    with pytest.raises(ConfigError, match="forgetting factor in"):
        RLSSettings(forgetting=-0.1)
    with pytest.raises(ConfigError, match="rls.regressor_correction: got 'yes'; allowed: true or false"):
        RLSSettings(regressor_correction="yes")
    with pytest.raises(ConfigError, match="positive-definite"):
        JointEKFSettings(estimate_damping=True, initial_covariance=(1, 0, 0, 0, 1, 0, 0, 0, 0))
    with pytest.raises(ConfigError, match="allowed: one of measurement, ekf, joint_ekf, rls"):
        make("fldb-adaptive", estimator="kalman")


def test_recording_has_the_estimates_bands_and_truth(tmp_path):
    """The rerun recording of an fldb-adaptive run: alpha, beta, +-2 sigma and the truth on the timeline.

    The logged estimate is the replayed estimator's (exactly: the same compiled replay), at every
    stride-th sample; the layout gets the two panels.
    """
    from graspsim.viz import recording

    sc = Scenario(reference_spec=SHORT, tissue=TRUTH, model=MODEL).with_noise(1.0, 1.0, seed=5)
    ctrl = make("fldb-adaptive")
    r = run(ctrl, sc)
    path = recording.save_rollouts(tmp_path / "a.rrd", {("c", "fldb-adaptive"): r}, stride=10)
    t, a = recording.read_series(path, "/c/fldb-adaptive/tissue/alpha")
    _, lo = recording.read_series(path, "/c/fldb-adaptive/tissue/alpha_low")
    _, true = recording.read_series(path, "/c/fldb-adaptive/tissue/beta_true")
    _, rep = _replay(ctrl, r)
    np.testing.assert_array_equal(a, rep["estimate"][::10, 0])
    np.testing.assert_allclose(a - lo, 2 * np.sqrt(rep["covariance"][::10, 0, 0]), rtol=1e-12)
    assert np.all(true == TRUTH.beta) and t.shape == a.shape
    (entry,) = recording.runs_in(path)
    assert entry.tissue_estimate
    names = [p.name for col in recording.layout([entry])["c"] for p in col]
    assert "fldb-adaptive: estimate of beta +-2 sigma [1/m]" in names


def test_the_4_state_predict_is_the_general_one():
    """The scalar 4-state covariance step equals the general n-state loop (run with a 5th, inert state).

    With ln d = ln d_model and a zero 5th row and column of P, the general 5-state step's 4x4
    block is the 4-state step exactly in algebra (the 5th state's walk only adds to P[4, 4]);
    round-off bound 1e-12 of the entries' scale.
    """
    from graspsim.controllers.estimation.joint_ekf import NMAX, joint_ekf_predict
    from graspsim.controllers.estimation.joint_ekf import STATE as JOINT

    sc = Scenario(tissue=TRUTH, model=MODEL).with_noise(5.0, 5.0)
    ep4, s4 = estimator_arrays("joint_ekf", sc)
    ep5, s5 = estimator_arrays("joint_ekf", sc, ekf=JointEKFSettings(estimate_damping=True))
    rng = np.random.default_rng(0)
    L = rng.standard_normal((4, 4)) * np.array([1e-3, 1e-2, 0.1, 0.1])
    P = np.zeros((NMAX, NMAX))
    P[:4, :4] = L @ L.T
    for s in (s4, s5):
        s[:4] = (0.03, -0.02, math.log(40.0), math.log(12.0))
        s[JOINT.P:JOINT.P + NMAX * NMAX] = P.ravel()
    s5[4] = math.log(ep5[2])
    joint_ekf_predict(ep4, s4, 17.0)
    joint_ekf_predict(ep5, s5, 17.0)
    P4 = s4[JOINT.P:JOINT.P + NMAX * NMAX].reshape(NMAX, NMAX)[:4, :4]
    P5 = s5[JOINT.P:JOINT.P + NMAX * NMAX].reshape(NMAX, NMAX)[:4, :4]
    np.testing.assert_allclose(P4, P5, rtol=0, atol=1e-12 * np.max(np.abs(P4)))
    np.testing.assert_allclose(s4[:4], s5[:4], rtol=1e-14)


# ------------------------------------------------------------------ consistency (NEES)
def test_nees_of_a_consistent_gaussian_error_is_its_dimension():
    """Errors drawn from N(0, P_k) with P_k known: e^T P^-1 e is chi-square with n degrees of
    freedom, so its mean over 20 000 samples is n within 5 standard errors (sqrt(2n / N)), and
    the average over M = 10 such runs falls inside anees_band at about its rate (95 %, +-2 %)."""
    from graspsim.experiments.stats import anees_band, nees

    rng = np.random.default_rng(5)
    n, N, M = 3, 20000, 10
    A = rng.normal(size=(N, n, n))
    P = A @ A.transpose(0, 2, 1) + 0.1 * np.eye(n)
    L = np.linalg.cholesky(P)
    runs = [nees((L @ rng.normal(size=(N, n, 1)))[..., 0], P) for _ in range(M)]
    assert abs(np.mean(runs[0]) - n) < 5 * math.sqrt(2 * n / N)
    lo, hi = anees_band(n, M)
    inside = np.mean((np.mean(runs, axis=0) >= lo) & (np.mean(runs, axis=0) <= hi))
    assert 0.93 <= inside <= 0.97
    assert nees(np.array([[2.0, 0.0, 0.0]]), np.eye(3)[None] * 4.0)[0] == pytest.approx(1.0, rel=1e-15)


def test_identify_reports_the_joint_ekfs_nees():
    """The identification study's NEES blocks, recomputed by hand from the replayed filter at one
    kept sample (the same state, the same covariance, an explicit inverse instead of a solve):
    equal to 1e-9 relative (P's condition number ~1e6 at these scales, times round-off)."""
    from graspsim.controllers.estimation.identification import log_covariances, replay
    from graspsim.experiments import identify

    sc = Scenario(reference_spec=SHORT)
    res = identify.study(sc, noise_levels=(5.0,), seeds=(0, 1, 2))
    lvl = res["levels"][0]
    assert set(lvl["nees"]) == {"state", "parameters", "joint"}
    assert lvl["nees"]["joint"]["dimension"] == 4 and 0.0 <= lvl["nees"]["joint"]["inside"] <= 1.0
    assert any("ANEES" in line for line in identify.summary_lines(res))
    # by hand: seed 0, the 10th kept sample (t = 0.1 s)
    scn = sc.with_noise(5.0, 5.0, seed=0)
    ctrl = make("fldb-adaptive")
    r = run(ctrl, scn)
    ep, s0 = ctrl.estimator_arrays
    raw = replay(ep, s0, r.y, r.u_cmd, keep_state=True)["raw"]
    k = 10 * identify.NEES_EVERY
    P = log_covariances(raw[k:k + 1], ep)[0]
    e = np.array([raw[k, 0] - r.x[k, 0], raw[k, 1] - r.x[k, 1],
                  raw[k, 2] - math.log(sc.tissue.alpha), raw[k, 3] - math.log(sc.tissue.beta)])
    want = e @ np.linalg.inv(P) @ e
    got = identify._nees_series(raw, ep, r.x[:-1], (sc.tissue.alpha, sc.tissue.beta))["joint"][10]
    assert got == pytest.approx(want, rel=1e-9)
    assert lvl["runs"][0]["nees"]["joint"] > 0 and "nees_series" not in lvl["runs"][0]


def test_final_error_is_the_mean_and_spread_of_the_relative_errors():
    """Three seeds whose final alpha is 0.9, 1.0, 1.1 of the truth (and beta exact): bias 0, sd 0.1
    (ddof 1), standard error 0.1/sqrt(3), largest |error| 0.1; beta all zero."""
    from graspsim.experiments.identify import final_error

    runs = [{"final": {"alpha": 25.0 * f, "beta": 15.0}} for f in (0.9, 1.0, 1.1)]
    fe = final_error(runs, (25.0, 15.0))
    assert fe["alpha"]["bias"] == pytest.approx(0.0, abs=1e-15)
    assert fe["alpha"]["sd"] == pytest.approx(0.1, rel=1e-12)
    assert fe["alpha"]["standard_error"] == pytest.approx(0.1 / math.sqrt(3), rel=1e-12)
    assert fe["alpha"]["max_abs"] == pytest.approx(0.1, rel=1e-12)
    assert fe["beta"] == {"bias": 0.0, "sd": 0.0, "standard_error": 0.0, "max_abs": 0.0}


@pytest.mark.parametrize("correct", [True, False])
def test_rls_regressor_has_the_noise_free_mean_when_corrected(correct):
    """The grid RLS's regressor at a fixed position p0 under Gaussian position noise of the scenario's std.

    Its filter H has unit DC gain, so the filtered regressor's time average is the mean of its input:
    the lognormal mean E[e^{beta_j (p0 + n)}] - 1 = e^{beta_j p0 + beta_j^2 sigma_p^2 / 2} - 1 raw,
    e^{beta_j p0} - 1 with the correction (an independent truth: the moment generating function
    of the Gaussian). The time average of H's output is the input's over the same window but for
    H's memory at the window's two ends (a 0.15-s time constant against 5 s), so its standard error
    is about the white input's, its std over the square root of the samples; the test's standard
    error is twice that, for those ends, and the tolerance 4 of them. At 5 % noise the raw bias at
    the stiffest grid point (2 beta) is 6 of them, which the corrected case must exclude.
    """
    sc = Scenario(tissue=MODEL, model=MODEL).with_noise(0.0, 5.0, seed=0)
    settings = RLSSettings(grid_points=3, beta_grid=(0.5, 2.0), regressor_correction=correct)
    ep, s = estimator_arrays("rls", sc, rls=settings)
    _, sigma_p, _ = noise_levels(sc)
    p0 = math.log1p(1.0) / MODEL.beta  # e^{beta p0} = 2: the model's hold at its force alpha
    rng = np.random.default_rng(7)
    n, skip = 60_000, 10_000  # 6 s at 0.1 ms; the first second is H's transient from rest
    ys = p0 + sigma_p * rng.standard_normal(n)
    blocks = [STATE.grid + POINT.size * j + POINT.h_phi for j in range(3)]
    acc = np.zeros(3)
    for k in range(n):
        rls_correct(ep, s, ys[k], float("nan"))
        rls_predict(ep, s, 0.0)
        if k >= skip:
            acc += s[blocks]
    mean = acc / (n - skip)
    for j, bj in enumerate(MODEL.beta * np.array([0.5, 1.0, 2.0])):
        want = math.expm1(bj * p0 + (0.0 if correct else 0.5 * bj * bj * sigma_p**2))
        se = 2.0 * math.exp(bj * p0) * bj * sigma_p / math.sqrt(n - skip)
        assert abs(mean[j] - want) <= 4 * se, (bj, mean[j], want, se)
    if correct:  # and the raw expectation is excluded at the stiffest grid point
        bj = 2.0 * MODEL.beta
        assert abs(mean[2] - math.expm1(bj * p0 + 0.5 * bj * bj * sigma_p**2)) > 4 * se


def test_prior_draws_have_the_joint_ekfs_prior_covariance():
    """The NEES study's beliefs: ln(model / truth) over 2000 seeds is N(0, P0) of the joint EKF.

    A correlated P0 given explicitly; the sample covariance's entries within 4 standard errors
    (for a Gaussian, var(s_ij) = (P_ij^2 + P_ii P_jj) / N), the mean within 4 of its own.
    The same seed gives the same belief, and the noise streams are not touched.
    """
    from graspsim.experiments.identify import prior_draw

    P0 = np.array([[0.49, -0.3], [-0.3, 0.36]])
    settings = JointEKFSettings(initial_covariance=tuple(P0.ravel()))
    sc = Scenario(tissue=TRUTH).with_noise(5.0, 5.0, seed=0)
    n = 2000
    drawn = [prior_draw(sc, settings, seed) for seed in range(n)]
    e = np.array([[math.log(b.belief.alpha / TRUTH.alpha), math.log(b.belief.beta / TRUTH.beta)] for b in drawn])
    C = np.cov(e.T)
    se = np.sqrt((P0**2 + np.outer(np.diag(P0), np.diag(P0))) / n)
    assert np.all(np.abs(C - P0) <= 4 * se), (C, P0)
    assert np.all(np.abs(e.mean(axis=0)) <= 4 * np.sqrt(np.diag(P0) / n))
    again = prior_draw(sc, settings, 5)
    assert (again.belief.alpha, again.belief.beta) == (drawn[5].belief.alpha, drawn[5].belief.beta)
    assert again.tissue == sc.tissue and again.seed == sc.seed


def test_prior_draws_refuse_the_rls(capsys):
    assert main(["identify", "--prior-draws", "--set", "estimator=rls", "--seeds", "1", "--noise", "0"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--prior-draws" in err[0] and "allowed: only with the joint EKF" in err[0], err
