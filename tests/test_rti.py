"""Real-time iteration (controllers/optimal/rti.py) against the converged solves of the same NLP.

The truth is the NLP solved to tolerance (fatrop, tol 1e-10, itself checked against cold IPOPT
in tests/test_mpc.py) and, for the QP, a direct sparse solve of its KKT system (scipy), which
HPIPM's Riccati recursion must reproduce. Speed figures are in ``graspsim bench`` only.
"""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sps
import scipy.sparse.linalg as spla

from graspsim.controllers import make
from graspsim.controllers.optimal.rti import RTISolver, rti_solver
from graspsim.controllers.optimal.transcription import TranscriptionOptions, problem
from graspsim.errors import ConfigError, SolverError
from graspsim.presets import Conventions, Scenario
from graspsim.reference import ReferenceSpec
from graspsim.runner import run

SHORT = ReferenceSpec(hold_start=0.5, hold_end=1.5, ramp_down_end=2.0, corner_width=0.15, t_final=3.0)
COARSE = Conventions(sample_period=1e-3)
CONDITIONS = [(0.0, 0.0), (5.0, 0.0), (0.0, 5.0), (5.0, 5.0)]
"""The paper's four noise conditions (input %, output %), Sec. V."""


@pytest.fixture(scope="module")
def setup():
    """The paper's MPC problem (t_p = 1 s, 100 intervals, Radau 3) solved at t = 0.3 s and 10 ms later.

    The first plan starts at rest 11 mm behind the reference (a large correction, where the
    tissue's exponential bends the problem most); the second from one interval along it with an
    estimate error of (0.1 mm, 1 mm/s), warm-started from the first shifted by one interval.
    """
    sc = Scenario()
    pr = problem(sc.tissue, sc.weights, 100, TranscriptionOptions(solver="fatrop", warm_start=True))
    table = pr.reference_table(sc.reference, 300)
    first = pr.solve((0.0, 0.0), table[30:130], t0=0.30)
    x0 = first.x_mesh[1] + np.array([1e-4, 1e-3])  # one interval on, with an estimate error
    start = pr.shift(first.raw, 1)
    truth = pr.solve(x0, table[31:131], t0=0.31, start=start)
    return pr, table[31:131], x0, start, truth


@pytest.mark.parametrize("qp_solver,condense", [("riccati", True), ("hpipm", False)])
def test_qp_step_equals_the_kkt_solve(setup, qp_solver, condense):
    """The RTI's step and multipliers solve the equality-constrained QP's KKT system.

    No bounds are active (unconstrained force), so the QP is the linear system
    [H A^T; A 0] [dw; lam] = [-grad f; -g]; solved by SuperLU it agrees with HPIPM's interior
    point on the uncondensed QP to 1e-7 in the scaled variables (HPIPM's residual tolerances,
    ~1e-8), and with the Riccati recursion on the condensed QP (a direct solve: measured 5e-11,
    SuperLU's own round-off on this KKT matrix) to the same bound.
    """
    pr, ref, x0, start, _ = setup
    rti = RTISolver(pr, qp_solver=qp_solver, condense=condense)
    rti.prepare(ref, start=start, x0_guess=x0)
    w = np.array(start["x"])
    p = pr.arguments(x0, ref, start=start)["p"]
    H = sps.csc_matrix(rti._prep(w, p, start["lam_g"])[0].sparse())
    A = sps.csc_matrix(rti._prep(w, p, start["lam_g"])[2].sparse())
    grad = np.array(rti._prep(w, p, start["lam_g"])[1]).ravel()
    g = np.array(rti._resid(w, p)[0]).ravel()
    kkt = sps.bmat([[H, A.T], [A, None]]).tocsc()
    sol_kkt = spla.spsolve(kkt, np.concatenate([-grad, -g]))
    dw, lam = sol_kkt[: pr.nw], sol_kkt[pr.nw:]
    sol = rti.feedback(x0, t0=0.31)
    assert sol.stats["qp"] == ("riccati" if condense else "hpipm_full")
    assert np.max(np.abs(dw)) > 1e-3  # a real step
    np.testing.assert_allclose(sol.raw["x"] - w, dw, rtol=0, atol=1e-7)
    np.testing.assert_allclose(sol.raw["lam_g"], lam, rtol=0, atol=1e-6 * np.max(np.abs(lam)))


@pytest.mark.parametrize("input_limit", [None, 20.0])
def test_condensed_step_equals_the_uncondensed_one(setup, input_limit):
    """The collocation states eliminated per interval (controllers/optimal/condensing.py), the QP solved by
    HPIPM or by the Riccati recursion: the same step and multipliers as HPIPM on the QP as it stands.

    Condensing is an exact elimination, so the steps differ by the QP solvers' tolerances only.
    Equalities only, HPIPM's interior point ends ~1e-10 from the KKT point (measured 2.4e-10 in the
    step, 1e-12 relative in the multipliers; allowed 1e-7 and 1e-6). With the limit (20 N, active:
    the unconstrained plan reaches 22.4 N; the Riccati solver then hands the QP to HPIPM on the
    condensed QP) both interior points stop at HPIPM's "balance" tolerances with the bounds'
    complementarity ~1e-8 (measured 6e-6 N in the step of a 20-N force, 1.4e-7 relative in lam_g,
    1.1e-6 in lam_x; allowed 5e-5, 1e-5 and 1e-5).
    """
    atol_x, rtol_lam = (1e-7, 1e-6) if input_limit is None else (5e-5, 1e-5)
    pr, ref, x0, start, _ = setup
    full = RTISolver(pr, qp_solver="hpipm", condense=False).solve(
        x0, ref, t0=0.31, start=start, input_limit=input_limit
    )
    assert full.stats["qp"] == "hpipm_full"
    for qp_solver, used in (("hpipm", "hpipm"), ("riccati", "riccati" if input_limit is None else "hpipm")):
        sol = rti_solver(pr, qp_solver=qp_solver).solve(x0, ref, t0=0.31, start=start, input_limit=input_limit)
        assert sol.stats["qp"] == used
        assert np.max(np.abs(sol.raw["x"] - start["x"])) > 1e-3  # a real step
        np.testing.assert_allclose(sol.raw["x"], full.raw["x"], rtol=0, atol=atol_x)
        for lam in ("lam_g", "lam_x"):
            scale = max(np.max(np.abs(full.raw[lam])), 1e-12)
            np.testing.assert_allclose(sol.raw[lam], full.raw[lam], rtol=0, atol=rtol_lam * scale)
        np.testing.assert_allclose(sol.costate, full.costate, rtol=0, atol=rtol_lam * np.max(np.abs(full.costate)))
        assert abs(sol.objective - full.objective) <= 1e-8 * full.objective


def test_small_pivot_falls_back_to_the_uncondensed_qp(setup, monkeypatch):
    """A collocation matrix whose LU pivot is below PIVOT_MIN is not condensed: that step solves
    the full QP (forced here by raising the threshold; measured pivots are O(1)), the same step."""
    from graspsim.controllers.optimal import rti as rti_module

    pr, ref, x0, start, _ = setup
    rti = rti_solver(pr)
    normal = rti.solve(x0, ref, t0=0.31, start=start)
    monkeypatch.setattr(rti_module, "PIVOT_MIN", np.inf)
    forced = rti.solve(x0, ref, t0=0.31, start=start)
    assert (normal.stats["qp"], forced.stats["qp"]) == ("riccati", "hpipm_full")
    np.testing.assert_allclose(forced.raw["x"], normal.raw["x"], rtol=0, atol=1e-7)


def test_fixed_end_is_condensed_for_hpipm_only():
    """A fixed end (Eq. 18) adds constraint rows on z_K: the Riccati recursion of the initial-value
    problem does not cover it (ConfigError naming qp_solver); HPIPM on the condensed QP does, and
    its step equals the uncondensed one (HPIPM's tolerance, as above)."""
    sc = Scenario()
    pr = problem(sc.tissue, sc.weights, 20, TranscriptionOptions(solver="fatrop", warm_start=True, terminal="fixed"))
    ref = pr.reference_table(sc.reference, 60)[30:50]
    sol = pr.solve((0.0, 0.0), ref, t0=0.3, x_final=tuple(ref.mesh[-1, :2]))
    with pytest.raises(ConfigError, match="qp_solver"):
        RTISolver(pr)
    x0 = sol.x_mesh[0] + np.array([2e-4, 1e-3])
    xf = tuple(ref.mesh[-1, :2])
    a = RTISolver(pr, qp_solver="hpipm").solve(x0, ref, t0=0.3, start=sol.raw, x_final=xf)
    b = RTISolver(pr, qp_solver="hpipm", condense=False).solve(x0, ref, t0=0.3, start=sol.raw, x_final=xf)
    assert a.stats["qp"] == "hpipm" and np.max(np.abs(a.raw["x"] - sol.raw["x"])) > 1e-4
    np.testing.assert_allclose(a.raw["x"], b.raw["x"], rtol=0, atol=1e-7)


def test_one_step_from_the_shifted_plan_is_near_the_optimum(setup):
    """One Gauss-Newton step from the shifted previous plan lands near the converged plan.

    Measured: 1.5e-3 N in u (of 22 N), 5.7e-6 relative in J; allowed 5e-3 N and 1e-4. A second
    step contracts at Gauss-Newton's linear rate (measured 2.8e-5 N, a factor 0.018; allowed
    1e-4 N and a factor 0.1).
    """
    pr, ref, x0, start, truth = setup
    rti = RTISolver(pr)
    one = rti.solve(x0, ref, t0=0.31, start=start)
    assert one.stats["success"] and one.stats["iterations"] == 1
    e1 = np.max(np.abs(one.u - truth.u))
    assert e1 < 5e-3
    assert abs(one.objective - truth.objective) / truth.objective < 1e-4
    two = rti.solve(x0, ref, t0=0.31, start=one.raw)
    e2 = np.max(np.abs(two.u - truth.u))
    assert e2 < 1e-4 and e2 < 0.1 * e1


def test_cpu_timing_is_asked_for_and_changes_no_number(setup):
    """The thread's CPU time of a step is read only with ``cpu_timing`` (a system call per phase):
    the step is then the same to the last bit, and its CPU time is positive."""
    pr, ref, x0, start, _ = setup
    plain = RTISolver(pr).solve(x0, ref, t0=0.31, start=start)
    timed = RTISolver(pr, cpu_timing=True).solve(x0, ref, t0=0.31, start=start)
    assert "cpu_time" not in plain.stats
    assert timed.stats["cpu_time"] > 0.0
    np.testing.assert_array_equal(timed.raw["x"], plain.raw["x"])
    assert timed.objective == plain.objective


def test_exact_hessian_converges_quadratically(setup):
    """With the Lagrangian's Hessian each step is Newton's: the error squares (up to a constant).

    Measured errors in u: 3.5e-5 N, then 5.6e-11 N; required: e2 <= 1e3 e1^2 (in N) and
    e2 < 1e-8 N (a linear rate like Gauss-Newton's, ~0.02 per step, would leave ~7e-7 N).
    """
    pr, ref, x0, start, truth = setup
    rti = RTISolver(pr, hessian="exact")
    one = rti.solve(x0, ref, t0=0.31, start=start)
    two = rti.solve(x0, ref, t0=0.31, start=one.raw)
    e1 = np.max(np.abs(one.u - truth.u))
    e2 = np.max(np.abs(two.u - truth.u))
    assert e2 < 1e-8 and e2 <= 1e3 * e1**2


def test_converged_point_is_a_fixed_point(setup):
    """At the NLP's solution the QP step is zero: the plan and the costates do not move.

    The solution satisfies the KKT conditions to fatrop's 1e-10; the step is then of that
    size (measured 8e-11 N and 2e-12 relative; allowed 1e-7 N in u, 1e-6 relative in the costates).
    """
    pr, ref, x0, _, truth = setup
    sol = rti_solver(pr).solve(x0, ref, t0=0.31, start=truth.raw)
    np.testing.assert_allclose(sol.u, truth.u, rtol=0, atol=1e-7)
    scale = np.max(np.abs(truth.costate))
    np.testing.assert_allclose(sol.costate, truth.costate, rtol=0, atol=1e-6 * scale)


def test_preparation_does_not_need_the_state(setup):
    """The split is exact: preparing with a wrong x0 and feeding back the right one is one solve."""
    pr, ref, x0, start, _ = setup
    rti = RTISolver(pr)
    assert rti.split_exact
    full = rti.solve(x0, ref, t0=0.31, start=start)
    rti.prepare(ref, start=start, x0_guess=(0.02, -0.1))
    split = rti.feedback(x0, t0=0.31)
    np.testing.assert_allclose(split.raw["x"], full.raw["x"], rtol=0, atol=1e-12)
    with pytest.raises(RuntimeError, match="before prepare"):
        rti.feedback(x0)


def test_input_limit_is_kept_by_the_step(setup):
    """|u| <= 20 N (the unconstrained plan reaches 22.4 N): the QP's bounds keep the step's force
    in range, and it lands near the converged constrained plan in one step although the active
    set changes (measured 1.8e-2 N, the linearisation's error; allowed 5e-2 N)."""
    pr, ref, x0, start, _ = setup
    sol = rti_solver(pr).solve(x0, ref, t0=0.31, start=start, input_limit=20.0)
    truth = pr.solve(x0, ref, t0=0.31, input_limit=20.0)
    assert np.max(truth.u) > 20.0 - 1e-6  # the bound is active
    assert np.max(sol.u) <= 20.0 + 1e-6
    np.testing.assert_allclose(sol.u, truth.u, rtol=0, atol=5e-2)


def test_options_are_validated(setup):
    pr = setup[0]
    with pytest.raises(ConfigError, match="hessian"):
        RTISolver(pr, hessian="bfgs")
    with pytest.raises(ConfigError, match="qp_solver"):
        RTISolver(pr, qp_solver="qrqp")
    with pytest.raises(ConfigError, match="condense"):
        RTISolver(pr, qp_solver="riccati", condense=False)
    with pytest.raises(ConfigError, match="rti_qp_solver"):
        make("mpc", mode="rti", rti_qp_solver="osqp")
    with pytest.raises(ConfigError, match="start"):
        RTISolver(pr).solve((0.0, 0.0), setup[1])
    with pytest.raises(ConfigError, match="mode"):
        make("mpc", mode="fast")
    with pytest.raises(ConfigError, match="warm_start"):
        make("mpc", mode="rti", warm_start="none")
    with pytest.raises(ConfigError, match="applied_horizon"):
        make("mpc", applied_horizon=0.015)  # more than h = 10 ms and not a multiple of it
    sc = Scenario(reference_spec=SHORT, conventions=COARSE)
    with pytest.raises(ConfigError, match="applied_horizon"):
        make("mpc", applied_horizon=0.0015).reset(sc)  # not a whole number of 1-ms samples


def test_replans_inside_an_interval_read_the_reference_at_their_own_time():
    """Re-planning every 2 ms on a 10-ms mesh: each horizon's reference window is the reference
    at that horizon's own collocation times (to round-off in the times, 1e-12)."""
    sc = Scenario(reference_spec=SHORT, conventions=COARSE)
    c = make("mpc", applied_horizon=0.002)
    run(c, sc)
    assert c.info()["n_solves"] == 1500
    for rec in c.solves[:7] + c.solves[500:505]:
        want = c._problem.reference_samples(sc.reference, rec["t"])
        got = c._ref_window(rec["k"])
        np.testing.assert_allclose(got.points, want.points, rtol=0, atol=1e-12)
        np.testing.assert_allclose(got.mesh, want.mesh, rtol=0, atol=1e-12)


@pytest.mark.parametrize("noise", CONDITIONS)
def test_rti_cost_is_the_converged_cost_short(noise):
    """RTI's J within 1 % of the converged MPC's at the same 10-ms re-plans (3-s grasp, 1-ms samples).

    Same noise streams, same EKF; only the solve differs. Measured differences ~1e-6 relative.
    """
    sc = Scenario(reference_spec=SHORT, conventions=COARSE).with_noise(*noise, seed=3)
    conv = run(make("mpc", applied_horizon=0.01), sc)
    rti = run(make("mpc", applied_horizon=0.01, mode="rti"), sc)
    assert rti.controller_info["mode"] == "rti"
    assert rti.controller_info["rti_fallbacks"] == 0  # every re-plan after the first was one QP
    assert all(s["iterations"] == 1 for s in rti.controller_info["solves"][1:])
    assert abs(rti.cost.total - conv.cost.total) <= 0.01 * conv.cost.total


def test_mpc_rti_variant_at_1khz_plain_and_compiled_equal():
    """The registered ``mpc_rti`` re-plans every 1 ms; both loop paths give the same numbers.

    The two plants' RK4 round differently (~1e-16 m), and each RTI step is a linear solve of
    that input: the forces agree to 1e-8 N, J to 1e-8 relative.
    """
    sc = Scenario(reference_spec=SHORT, conventions=COARSE).with_noise(1.0, 2.0, seed=5)
    a = run(make("mpc_rti"), sc, fast=True)
    b = run(make("mpc_rti"), sc, fast=False)
    assert a.controller_info["name"] == "mpc_rti"
    assert a.controller_info["applied_horizon"] == 0.001
    assert a.controller_info["n_solves"] == b.controller_info["n_solves"] == 3000
    np.testing.assert_allclose(a.u_cmd, b.u_cmd, rtol=0, atol=1e-8)
    assert abs(a.cost.total - b.cost.total) <= 1e-8 * a.cost.total


def test_rti_failure_raises_solver_error():
    """A QP that HPIPM (on the condensed QP) cannot solve in its iteration limit is a SolverError, not a silent plan
    (MPC's ``rti_fallback``, on by default, solves that re-plan to convergence instead)."""
    sc = Scenario(reference_spec=SHORT, conventions=COARSE)
    pr = problem(sc.tissue, sc.weights, 100, TranscriptionOptions(solver="fatrop", warm_start=True))
    ref = pr.reference_table(sc.reference, 100)
    sol = pr.solve((0.0, 0.0), ref)
    rti = RTISolver(pr, qp_solver="hpipm", qp_max_iter=1)
    with pytest.raises(SolverError):
        rti.solve((0.01, 0.0), ref, start=sol.raw)
    # with the fallback the re-plan is solved to convergence instead, and says so
    fb = RTISolver(pr, qp_solver="hpipm", qp_max_iter=1, fallback=True).solve((0.01, 0.0), ref, start=sol.raw)
    assert fb.stats["fallback"] and fb.stats["rti_status"] == "Maximum_Iterations_Exceeded"
    assert fb.stats["success"]


@pytest.mark.slow
@pytest.mark.parametrize("applied_horizon", [0.01, 0.001])
@pytest.mark.parametrize("noise", CONDITIONS)
def test_rti_cost_is_the_converged_cost_paper(noise, applied_horizon):
    """Paper preset (20 s at 0.1 ms, ODE, seed 0): RTI's J within 1 % of the converged MPC's,
    re-planning every 10 ms and every 1 ms. Measured: ~1e-6 relative."""
    sc = Scenario().with_noise(*noise, seed=0)
    conv = run(make("mpc", applied_horizon=applied_horizon), sc)
    rti = run(make("mpc", applied_horizon=applied_horizon, mode="rti"), sc)
    assert rti.controller_info["rti_fallbacks"] == 0
    assert abs(rti.cost.total - conv.cost.total) <= 0.01 * conv.cost.total
