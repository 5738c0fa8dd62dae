"""The joint EKF with memory and ``mpc-adaptive`` that learns a relaxation.

Truths we did not write: the QLV plant's own dynamics (the filter's Jacobian is their derivative,
by central differences), the state EKF (the filter with nothing to learn is it), a QLV truth's
fractions (learned on the true basis), the reference tables of a fixed QLV belief, integrated
from rest by RK4 (the learner's windows started from the same state), and the plain Python loop.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from graspsim import tissues
from graspsim.controllers import make
from graspsim.controllers.estimation import memory_ekf as M
from graspsim.controllers.estimation.identification import (
    JointEKFSettings,
    estimator_arrays,
    ident_correct,
    ident_predict,
    replay,
)
from graspsim.controllers.estimation.state_ekf import EKFSettings, ekf_params, filter_record, initial_state
from graspsim.controllers.feedback.feedforward import feedforward, sample_times
from graspsim.controllers.mpc.model_windows import MemoryTables
from graspsim.controllers.optimal.transcription import TranscriptionOptions, problem
from graspsim.errors import ConfigError
from graspsim.presets import Scenario
from graspsim.reference import ReferenceSpec
from graspsim.runner import run
from graspsim.tissues import dynamics as D

BASIS = (0.1, 1.0, 10.0)
QLV = tissues.make("qlv", g=(0.3, 0.2), tau=(0.5, 5.0))
TINY = ReferenceSpec(hold_start=0.2, hold_end=0.35, ramp_down_end=0.5, corner_width=0.05, t_final=0.6)
BRIEF = ReferenceSpec(hold_start=0.08, hold_end=0.15, ramp_down_end=0.22, corner_width=0.03, t_final=0.25)
"""A quarter-second grasp: the plain loop runs the filter and the plant in Python, ~4 ms a sample."""


def test_memory_jacobian_is_the_derivative_of_the_qlv_plant():
    """Rows x1, x2 of F against the transition of central differences of the QLV plant's rates in
    (x1, x2, g) with the memory's history held (zeta_i = F_e(x1) - I_i / tau_i): F = I + A dt +
    (A dt)^2 / 2 from the finite-difference A (step 1e-6 relative: truncation ~1e-12, round-off
    ~1e-10 of the largest entry), at a state off the reference."""
    ep, s = estimator_arrays("joint_ekf", Scenario(), ekf=JointEKFSettings(relaxation_basis=BASIS))
    n, nx, nq = M.memory_sizes(ep)
    a, b, dt = 25.0, 15.0, 1e-4
    q0 = np.r_[0.02, 0.05, 0.1, 0.2, 0.15]
    zeta0 = np.r_[3.0, 2.0, 1.0]
    s[:nq] = q0
    s[M.STATE.zeta:M.STATE.zeta + n] = zeta0
    history = (a * (np.exp(b * q0[0]) - 1) - zeta0) * np.array(BASIS)  # I_i, held

    def rates(q):
        zeta = a * (np.exp(b * q[0]) - 1) - history / np.array(BASIS)
        rec = tissues.make("qlv", alpha=a, beta=b, g=tuple(q[2:]), tau=BASIS)
        return np.r_[D.dynamics(np.r_[q[:2], zeta], 3.0, rec, mass=2.0, damping=0.5)[:2], np.zeros(n)]

    A = np.zeros((nq, nq))
    for j in range(nq):
        e = 1e-6 * max(1.0, abs(q0[j]))
        qp, qm = q0.copy(), q0.copy()
        qp[j] += e
        qm[j] -= e
        A[:, j] = (rates(qp) - rates(qm)) / (2 * e)
    F = np.eye(nq) + A * dt + A @ A * dt**2 / 2
    M.memory_predict(ep, s, 3.0)
    got = s[M.STATE.F:M.STATE.F + 2 * nq].reshape(2, nq)
    assert np.max(np.abs(got - F[:2])) <= 1e-9 * np.max(np.abs(A)) * dt


def test_memory_ekf_with_nothing_to_learn_is_the_state_ekf():
    """Learning off (no prior spread, no walk, g = 0): the internal states do not enter the force,
    so (x1, x2) and their covariance are the state EKF's with the velocity, to round-off (its mean is
    the QLV step with g_inf = 1, the same operations as the exponential RK4 up to ordering)."""
    sc = Scenario(reference_spec=TINY).with_noise(5.0, 5.0, seed=2)
    r = run(make("feedforward"), sc)
    ep, s0 = estimator_arrays("joint_ekf", sc, ekf=JointEKFSettings(relaxation_basis=BASIS, learn=False))
    out = replay(ep, s0, r.y, r.u_cmd)
    xs, Ps = filter_record(ekf_params(sc, EKFSettings()), initial_state(EKFSettings()), r.y[:, 0], r.u_cmd,
                           r.y[:, 1])
    assert np.max(np.abs(out["state"] - xs), axis=0) == pytest.approx([0, 0], abs=1e-12 * np.max(np.abs(xs)))
    assert out["estimate"][-1, :2] == pytest.approx([sc.tissue.alpha, sc.tissue.beta], rel=1e-12)


def test_memory_ekf_learns_the_fractions_on_the_true_basis():
    """The paper's 20-s grasp, open loop, on a QLV truth (g = 0.3, 0.2) at 0.01 % noise, on the
    truth's own basis: the relaxation G(t) = 1 - sum g_i (1 - e^{-t/tau_i}) it learns is the
    truth's within 0.05 over the hold (1-8 s), each fraction within 0.06 (measured 0.355, 0.182).
    Not closer: a fraction that meets its bound g_i >= 0 is conditioned on it, which collapses its
    variance, and the random walk (0.01 / sqrt(s)) then limits how fast it is learned again; the
    Cramer-Rao bound at this noise is ~2e-5. The elastic law stays the belief's, and the memory is
    the plant's internal states."""
    sc = replace(Scenario(), plant_tissue=QLV).with_noise(0.01, 0.01, seed=3)
    r = run(make("feedforward"), sc)
    ep, s0 = estimator_arrays("joint_ekf", sc.for_controllers(), ekf=JointEKFSettings(relaxation_basis=QLV.tau))
    out = replay(ep, s0, r.y, r.u_cmd, keep_state=True)
    g = M.memory_fractions(ep, out["raw"][-1])
    assert g == pytest.approx(QLV.g, abs=0.06)
    t = np.linspace(1.0, 8.0, 50)
    learned = tissues.make("qlv", g=tuple(g), tau=QLV.tau).relaxation(t)
    assert np.max(np.abs(learned - QLV.relaxation(t))) <= 0.05
    assert out["estimate"][-1, :2] == pytest.approx([25.0, 15.0], rel=1e-12)
    # the memory follows the plant's internal states (zeta_i is the plant's z_i): within 1 % of their peak
    z_true = r.x[:-1, 2:]
    z_est = out["raw"][:, M.STATE.zeta:M.STATE.zeta + 2]
    assert np.max(np.abs(z_est - z_true)) <= 0.01 * np.max(np.abs(z_true))


def test_memory_ekf_keeps_no_relaxation_where_there_is_none():
    """On the exponential truth the fractions stay at 0 on the three-term basis (noise 0.01 %: the
    model with g = 0 is the truth; clipping a fraction alone let them run to their bound)."""
    sc = replace(Scenario(), plant_tissue=tissues.make("qlv", g=(0.0, 0.0), tau=(0.5, 5.0))).with_noise(
        0.01, 0.01, seed=0)
    r = run(make("feedforward"), sc)
    ep, s0 = estimator_arrays("joint_ekf", sc.for_controllers(), ekf=JointEKFSettings(relaxation_basis=BASIS))
    out = replay(ep, s0, r.y, r.u_cmd, keep_state=True)
    assert np.max(out["raw"][:, 2:2 + len(BASIS)]) <= 0.01


def test_memory_windows_from_the_reference_state_are_the_reference_tables():
    """Started from the reference's own internal states at t_c, a window's zeta_r, u_ff (Eq. 1
    with the QLV force) and u_r are the fixed belief's reference tables, whose internal states are
    RK4 from rest on a 1-ms grid (error O(h^4), ~1e-11 N) while the windows integrate by parts
    with Simpson's rule: 1e-9 N. The sample feedforward is the feedforward controller's."""
    sc = replace(Scenario(), plant_tissue=QLV, model_tissue=QLV)
    ref = sc.belief_reference
    pr = problem(sc.belief, sc.task_weights, 100, TranscriptionOptions(), QLV)
    n, dt, per = sc.n_samples, sc.conventions.sample_period, 100
    n_mesh = -(-n // per) + 100
    t_mid = np.minimum(sample_times(n, dt), ref.spec.t_final)
    tables = MemoryTables(ref, pr, n_mesh, t_mid, [1.0 / t for t in QLV.tau])
    full = pr.reference_table(ref, n_mesh)
    for j in (0, 300, 900, 1500):
        want = full.window(j, 100)
        got, uff = tables.window(j, sc.belief, QLV, want.mesh[0, 4:], j * per, (j + 1) * per)
        assert np.max(np.abs(got.points - want.points)) <= 1e-9
        assert np.max(np.abs(got.mesh - want.mesh)) <= 1e-9
        assert np.max(np.abs(uff - feedforward(ref, t_mid[j * per:(j + 1) * per], QLV).u)) <= 1e-9


LEARNER = {"ekf": JointEKFSettings(relaxation_basis=QLV.tau), "applied_horizon": 0.05, "prediction_horizon": 0.2}
"""``mpc-adaptive`` learning the fractions on the QLV truth's basis, re-planning every 50 ms."""


@pytest.fixture(scope="module")
def learner_scenario():
    return replace(Scenario(reference_spec=BRIEF), plant_tissue=QLV).with_noise(5.0, 5.0, seed=5)


@pytest.fixture(scope="module")
def learner_fast(learner_scenario):
    return run(make("mpc-adaptive", **LEARNER), learner_scenario, fast=True)


def test_memory_learner_fast_path_equals_plain_path(learner_scenario, learner_fast):
    """The compiled law (TABLE_IDENT with the memory filter) against the plain loop, 1e-12 of scale,
    over the first two re-plan intervals: the memory filter of 1000 samples, the memory tables and
    two plans. The compiled filter may differ from numpy's in the last bit (on a CPU with AVX-512,
    numpy's own exp differs from the C library's, which the compiler calls, by one ulp for about
    5 % of arguments), and a plan is an NLP solved only to the solver's tolerance: from inputs
    that differ by round-off, the third plan already differs by about 1e-5 N on such machines, and
    the closed loop carries that on. So the paths are equal to round-off up to the third plan, and
    only to the solver after it; the filter alone is compared over the whole run by
    :func:`test_memory_filter_compiled_equals_plain_at_every_sample_of_a_run`."""
    sc, fast = learner_scenario, learner_fast
    plain = run(make("mpc-adaptive", **LEARNER), sc, fast=False)
    n = 2 * round(LEARNER["applied_horizon"] / sc.conventions.sample_period)  # the samples before the third plan
    rel = 1e-12
    assert np.max(np.abs(fast.x[:n] - plain.x[:n])) <= rel * np.max(np.abs(fast.x))
    assert np.max(np.abs(fast.u_cmd[:n] - plain.u_cmd[:n])) <= rel * np.max(np.abs(fast.u_cmd))


def test_memory_filter_compiled_equals_plain_at_every_sample_of_a_run(learner_fast):
    """The memory filter of a whole closed-loop run (5 re-plans, the fractions learned at 5 % noise),
    with no solver in the loop, on the run's recorded measurements and commands.

    * The compiled loop's filter is the compiled replay's on the same inputs: its final fractions
      are the replay's to the bit (the same functions, compiled without fast-math, so the same
      IEEE operations in the same order), and their sigmas, after the run's last time update,
      the replay's to round-off.
    * Each sample's update, time update with u_k then correction with y_{k+1}, run by the plain
      Python code from the compiled filter's state at k, gives the compiled state at k+1 to 1e-12
      of each entry's largest value over the run: one update from a shared state rounds each of
      its operations to 1.1e-16 and has no run over which to grow that (measured: at most 2.3e-16
      of an entry's scale, two ulps; 1e-12 leaves four orders for another CPU's library), while a
      wrong term in either path shows at its own size.

    Not one long plain replay compared sample by sample: a fraction at its bound g_i >= 0 is
    conditioned on g_i = 0 when a correction leaves it below 0, so a state one ulp apart can take
    the other branch (measured on an AVX-512 machine: at sample 406 one path held g_2 = 1.5e-12,
    the other conditioned it to 0, and the final g_1 differed by 1.3e-3). Starting each sample
    from the same state checks every update of the run without that branch's sensitivity."""
    r = learner_fast
    ep, s0 = r.trace["estimator_params"], r.trace["estimator_initial"]
    rec = replay(ep, s0, r.y, r.u_cmd, keep_state=True)
    final = r.controller_info["estimates"]["relaxation"]
    raw = rec["raw"]
    assert final["g"] == M.memory_fractions(ep, raw[-1]).tolist()  # the last time update keeps the mean
    last = raw[-1].copy()
    ident_predict(ep, last, r.u_cmd[-1])  # and adds the walk to P: one plain update, round-off
    sigma = np.sqrt(np.diag(M.memory_covariance_matrix(ep, last))[2:])
    assert final["sigma_g"] == pytest.approx(sigma, rel=1e-12)
    assert max(final["g"]) > 0.005  # it learned something: a replay of a filter that did nothing proves little
    worst = np.zeros(raw.shape[1])
    for k in range(raw.shape[0] - 1):
        s = raw[k].copy()
        ident_predict(ep, s, r.u_cmd[k])
        ident_correct(ep, s, r.y[k + 1, 0], r.y[k + 1, 1])
        worst = np.maximum(worst, np.abs(s - raw[k + 1]))
    scale = np.max(np.abs(raw), axis=0)
    assert np.all(worst <= 1e-12 * scale), np.nonzero(worst > 1e-12 * scale)[0]


def test_memory_learner_plans_on_what_it_learned_and_resolves_it():
    """Each plan is on the filter's fractions at its re-plan (the first on g = 0, the belief), and a
    recorded plan solved again cold by IPOPT on its own model and window gives the same force
    (IPOPT and fatrop to tol 1e-10 on the scaled NLP: 1e-6 N)."""
    sc = replace(Scenario(reference_spec=TINY), plant_tissue=QLV).with_noise(1.0, 1.0, seed=5)
    ctrl = make("mpc-adaptive", ekf=JointEKFSettings(relaxation_basis=QLV.tau), applied_horizon=0.05,
                prediction_horizon=0.2)  # a 20-interval horizon: the NLP builds in a fraction of the 1-s one's time
    run(ctrl, sc)
    solves = ctrl.info()["solves"]
    assert solves[0]["relaxation"] == [0.0, 0.0]
    assert any(g > 0 for g in solves[-1]["relaxation"])
    i = len(solves) - 1
    again = ctrl.resolve(i)
    plan = ctrl.plan(i)
    assert np.max(np.abs(np.asarray(again.u) - plan)) <= 1e-6


@pytest.mark.parametrize("bad, match", [
    ({"relaxation_basis": (0.1, -1.0)}, "relaxation_basis"),
    ({"relaxation_basis": (1.0, 1.0)}, "relaxation_basis"),
    ({"relaxation_basis": (0.1, 0.2, 0.5, 1.0, 2.0, 5.0)}, "relaxation_basis"),
    ({"relaxation_basis": (1.0,), "relaxation_max": 1.0}, "relaxation_max"),
    ({"relaxation_basis": (1.0,), "estimate_damping": True}, "relaxation_basis"),
    ({"relaxation_initial_std": -0.1}, "relaxation_initial_std"),
])
def test_bad_relaxation_settings_are_refused(bad, match):
    with pytest.raises(ConfigError, match=match):
        JointEKFSettings(**bad)


def test_controllers_that_cannot_use_a_memory_refuse_it():
    ekf = JointEKFSettings(relaxation_basis=BASIS)
    with pytest.raises(ConfigError, match="fldb-adaptive"):
        make("fldb-adaptive", ekf=ekf)
    with pytest.raises(ConfigError, match="mpc-robust"):
        make("mpc-robust-adaptive", joint_ekf=ekf)
    ctrl = make("mpc-adaptive", ekf=ekf, applied_horizon=0.005)  # inside an interval: mpc can, the windows cannot
    with pytest.raises(ConfigError, match="applied_horizon"):
        ctrl.check(Scenario())
