"""Model predictive control (Sec. IV-D) against the optimal open loop, and its two loop paths.

Structural checks use a short reference (ramps of 0.5 s, t_f = 3 s) at a 1 ms sample
period; the paper comparison runs the full 20 s at 0.1 ms (a few seconds: each MPC
solve of the paper's 1 s horizon takes a few ms). The fast solver (fatrop, the default)
is checked against cold IPOPT solves of the very same problems; speed figures are in
``graspsim bench`` only.

MPC's plans are a correction held per interval on top of the feedforward (its default);
where a test compares MPC with OLOPT's problem itself it plans one correction per
collocation point, as OLOPT does (``control="collocation"``), so that only the horizon differs.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from graspsim.controllers import make
from graspsim.controllers.optimal.transcription import CollocationProblem, TranscriptionOptions
from graspsim.errors import ConfigError, SolverError
from graspsim.params import TissueParams
from graspsim.presets import Conventions, Scenario
from graspsim.reference import ReferenceSpec
from graspsim.runner import run

SHORT = ReferenceSpec(hold_start=0.5, hold_end=1.5, ramp_down_end=2.0, corner_width=0.15, t_final=3.0)
COARSE = Conventions(sample_period=1e-3)


@pytest.fixture(scope="module")
def short():
    return Scenario(reference_spec=SHORT, conventions=COARSE)


@pytest.fixture(scope="module")
def open_loop(short):
    return run(make("olopt"), short)


def test_full_horizon_mpc_is_the_open_loop(short, open_loop):
    """t_p = t_a = t_f: one solve over the whole run is the open-loop problem of Eq. 12-18.

    With a stiff terminal cost Phi = w |x(t_f)|^2 (w = 1e8) the penalty enforces Eq. 18
    to O(1/w): J and u then equal OLOPT's to solver tolerance (measured 1.9e-12 relative
    in J, 7.6e-11 N in u; allowed 1e-9 and 1e-8 N). Solved by IPOPT, OLOPT's solver: the
    1e8 penalty leaves the KKT system too ill-conditioned for fatrop (500 iterations).
    """
    c = make("mpc", prediction_horizon=3.0, applied_horizon=3.0, terminal_weights=(1e8, 1e8),
             control="collocation", solver="ipopt")
    r = run(c, short)
    assert c.info()["n_solves"] == 1
    assert abs(r.cost.total - open_loop.cost.total) / open_loop.cost.total < 1e-9
    np.testing.assert_allclose(r.u_cmd, open_loop.u_cmd, rtol=0, atol=1e-8)


def test_free_end_effect_decays_with_the_slow_optimal_pole(short, open_loop):
    """Floating end (Eq. 24, Phi = 0) against x(t_f) = 0: an end effect, decaying backwards in time.

    The optimal loop's linearisation at rest has a slow pole (LQR on Eq. 3 at p = 0:
    -1.14/s, near -sqrt(q1/q2) = -1/s, and a fast one at -341/s), so the difference in u
    falls like exp(-1.14 (t_f - t)) from 8.7e-3 N at t_f. The free end is a relaxation:
    its NLP objective is the lower one; J differs by 9.2e-5 relative (allowed 2e-4).
    """
    import scipy.linalg as sla

    from graspsim.tissues.exponential import linearization

    A, B = linearization(0.0, short.tissue)
    rho = short.weights.rho(short.tissue)
    P = sla.solve_continuous_are(A, B, np.eye(2), np.array([[rho]]))
    slow = -max(np.linalg.eigvals(A - B @ (B.T @ P) / rho).real)
    c = make("mpc", prediction_horizon=3.0, applied_horizon=3.0, control="collocation")
    r = run(c, short)
    assert c.solves[0]["objective"] <= open_loop.controller_info["solver"]["objective"]
    assert abs(r.cost.total - open_loop.cost.total) / open_loop.cost.total < 2e-4
    du = np.abs(r.u_cmd - open_loop.u_cmd)
    t = r.t[:-1]
    end = du[t >= 2.5].max()
    early = du[t < 0.5].max()
    assert early < 3.0 * end * np.exp(-slow * 2.5)


def test_cost_approaches_open_loop_as_prediction_horizon_grows(short, open_loop):
    """Paper, Sec. V-E: enlarging t_p brings MPC's J towards OLOPT's (t_a = 0.25 s fixed).

    J may not fall strictly at every step (re-planning is not monotone in general), so
    we ask for a 2 % slack per step, a clear overall fall, and J(2 s) within 0.5 % of OLOPT
    (it may even dip below it by the free-end effect, < 1e-3: see the test above).
    """
    J = []
    for tp in (0.25, 0.5, 1.0, 2.0):
        J.append(run(make("mpc", prediction_horizon=tp, applied_horizon=0.25), short).cost.total)
    J0 = open_loop.cost.total
    assert all(j >= J0 * (1 - 1e-3) for j in J)
    assert all(b <= a * 1.02 for a, b in zip(J, J[1:]))
    assert J[-1] < J[0]
    assert abs(J[-1] - J0) / J0 < 5e-3


@pytest.mark.parametrize("estimator", ["measurement", "ekf"])
def test_plain_and_compiled_paths_equal(estimator):
    """The plain loop re-plans at the same samples from the same estimate: same numbers.

    The plant's compiled and Python RK4 round differently (~1e-16 m), so IPOPT sees
    inputs that differ at round-off; its answers then agree to ~1e-10 N.
    """
    sc = Scenario(reference_spec=SHORT, conventions=COARSE).with_noise(1.0, 2.0, seed=5)
    a = run(make("mpc", estimator=estimator, applied_horizon=0.5), sc, fast=True)
    b = run(make("mpc", estimator=estimator, applied_horizon=0.5), sc, fast=False)
    assert a.controller_info["n_solves"] == b.controller_info["n_solves"] == 6
    np.testing.assert_allclose(a.u_cmd, b.u_cmd, rtol=0, atol=1e-8)
    np.testing.assert_allclose(a.x, b.x, rtol=0, atol=1e-10)
    assert abs(a.cost.total - b.cost.total) <= 1e-8 * a.cost.total


def test_input_limit(short):
    """With |u| <= 24 N (below the 25 N hold force) every applied force obeys the bound
    (the plans bound u_ff + delta at the collocation points; the table is clipped at each sample)."""
    r = run(make("mpc", input_limit=24.0), short)
    assert r.u_cmd.max() <= 24.0 + 1e-6
    assert r.u_cmd.max() > 23.9


def test_solves_are_recorded_and_warm_started(short):
    c = make("mpc", applied_horizon=0.5)
    run(c, short)
    info = c.info()
    assert info["n_solves"] == 6
    assert [s["warm"] for s in info["solves"]] == [False] + [True] * 5
    assert all(s["status"] == "Solve_Succeeded" for s in info["solves"])
    assert info["solve_wall_time"]["median"] > 0


def test_not_converged_raises_solver_error(short):
    """A solve stopped at its iteration limit raises. From the feedforward start (delta = 0) fatrop
    solves an unconstrained plan within the 2 iterates that max_iter = 1 allows; with an active
    bound it needs 5-16, so the limit bites."""
    with pytest.raises(SolverError) as exc:
        run(make("mpc", max_iter=1, input_limit=24.0), short)
    assert "Maximum_Iterations_Exceeded" in exc.value.status


def test_options_are_validated():
    with pytest.raises(ConfigError, match="applied_horizon"):
        make("mpc", prediction_horizon=0.5, applied_horizon=1.0)
    with pytest.raises(ConfigError, match="estimator"):
        make("mpc", estimator="true")
    with pytest.raises(ConfigError, match="control_interval"):
        make("mpc", prediction_horizon=1.0, control_interval=0.003)
    sc = Scenario(reference_spec=SHORT, conventions=Conventions(sample_period=1e-3, measurement="position"))
    with pytest.raises(ConfigError, match="estimator"):
        make("mpc", estimator="measurement").reset(sc)
    make("mpc").reset(sc)  # the default EKF needs the position only


def test_paper_noise_free_open_loop_beats_mpc():
    """Sec. V-A, paper preset (0.1 ms, ODE, 20 s): OLOPT <= MPC (paper: 6.931e-7 <= 7.333e-7).

    OLOPT minimises J over all plans on the same mesh (a correction per collocation point,
    a richer family than MPC's held one) that end at rest; MPC's stitched plan ends at rest
    to within exp(-1.14 * 10 s) of the free end's effect (the reference rests from 10 s), so
    OLOPT's J can only be lower. Measured: OLOPT 5.985e-7, MPC 6.139e-7 (+2.6 %), feedforward
    6.185e-7.
    """
    sc = Scenario()
    J_ol = run(make("olopt"), sc).cost.total
    J_ff = run(make("feedforward"), sc).cost.total
    c = make("mpc")
    J_mpc = run(c, sc).cost.total
    gap = f"MPC - OLOPT = {J_mpc - J_ol:.4e} ({J_mpc / J_ol - 1:+.3%}; paper {7.333 / 6.931 - 1:+.3%})"
    print(f"\nnoise-free paper preset: OLOPT J = {J_ol:.4e}, MPC J = {J_mpc:.4e}, feedforward J = {J_ff:.4e}; {gap}")
    assert c.info()["n_solves"] == 20
    assert J_ol <= J_mpc, gap
    assert J_ol <= J_ff
    # within the paper's own ratio band: MPC is "slightly worse" (paper: +5.8 %)
    assert J_mpc / J_ol < 1.2, gap


def _grasp(mass, damping, alpha, beta, up, hold, rest):
    """Tissue (m, d, alpha, beta) and ramps of ``up`` s around a hold of ``hold`` s, corners a
    third of a ramp, t_f on the 10-ms mesh."""
    t_final = round(math.ceil((2 * up + hold + rest) / 0.01 - 1e-9) * 0.01, 2)
    spec = ReferenceSpec(hold_start=up, hold_end=up + hold, ramp_down_end=2 * up + hold,
                         corner_width=up / 3, t_final=t_final)
    return Scenario(tissue=TissueParams(mass=mass, damping=damping, alpha=alpha, beta=beta), reference_spec=spec)


@settings(max_examples=3, deadline=None, derandomize=True, suppress_health_check=[HealthCheck.too_slow])
@given(st.builds(_grasp, mass=st.floats(0.5, 4.0), damping=st.floats(0.1, 2.0), alpha=st.floats(10.0, 80.0),
                 beta=st.floats(8.0, 30.0), up=st.floats(0.3, 1.0), hold=st.floats(0.2, 1.5),
                 rest=st.floats(0.3, 1.0)))
def test_noise_free_mpc_costs_no_less_than_the_optimum(sc):
    """Noise-free, MPC (t_p = t_a = 1 s) is no better than the optimum over the whole run.

    MPC's stitched plan is one plan of the run: it cannot beat the free-end optimum over
    [0, t_f] (one MPC solve with t_p = t_a = t_f), which is OLOPT's problem without Eq. 18
    (a relaxation: measured up to 1.4e-3 below OLOPT's J when the rest after the ramps is
    short). Allowed: 1e-5 of J, the difference between the runner's O(dt) rectangle-rule bias
    (1e-4 of J) on two near-optimal plans (measured <= 7e-7). The gap to OLOPT is reported
    (measured over 14 random grasps: J_mpc / J_olopt = 1.0001-1.044, never below 1).
    """
    t_f = sc.reference_spec.t_final
    J_ol = run(make("olopt"), sc).cost.total
    J_free = run(make("mpc", prediction_horizon=t_f, applied_horizon=t_f, control="collocation"), sc).cost.total
    J_mpc = run(make("mpc"), sc).cost.total
    gap = (f"J_mpc = {J_mpc:.6e}, J_olopt = {J_ol:.6e} (MPC/OLOPT = {J_mpc / J_ol:.6f}), "
           f"free-end optimum {J_free:.6e} (/OLOPT = {J_free / J_ol:.7f}) on {sc}")
    assert J_mpc >= J_free * (1 - 1e-5), gap
    assert J_free <= J_ol * (1 + 1e-5), gap


@pytest.fixture(scope="module")
def noisy_mpc():
    """A warm-started MPC run (default solver) re-planning every 0.1 s from the EKF estimate: 30 solves."""
    sc = Scenario(reference_spec=SHORT, conventions=COARSE).with_noise(5.0, 5.0, seed=3)
    c = make("mpc", applied_horizon=0.1)
    run(c, sc)
    return c


def test_fast_solver_equals_cold_ipopt(noisy_mpc):
    """Each warm-started fast solve equals a cold IPOPT solve of the same problem.

    Both solvers stop at tol = 1e-10 on the scaled KKT conditions (objective J/rho and states
    O(1)): their optima then agree to ~1e-10 in u and, J being stationary there, closer in J
    (measured over the paper's 2000 re-plans: 3e-10 relative in J, 9e-11 N in u). The allowed
    1e-6 relative is 1e4 times the solver tolerance yet far below any
    modelling difference (the mesh changes J by ~1e-3): a wrong warm start, a solve stopped
    early or a mis-ordered structure shows up at 1e-4 or more.
    """
    c = noisy_mpc
    assert c.transcription.solver == "fatrop"
    assert len(c.solves) == 30 and all(s["status"] == "Solve_Succeeded" for s in c.solves)
    for i in (0, 1, 7, 15, 22, 29):
        ref = c.resolve(i, solver="ipopt")
        assert ref.stats["status"] == "Solve_Succeeded"
        J = c.solves[i]["objective"]
        assert abs(J - ref.objective) <= 1e-6 * abs(ref.objective)
        assert np.max(np.abs(c.plans[i] - ref.u)) <= 1e-6 * np.max(np.abs(ref.u))


@pytest.mark.parametrize("control", ["hold", "collocation"])
@pytest.mark.parametrize("solver", ["fatrop", "sqp"])
@pytest.mark.parametrize("terminal", ["free", "fixed"])
def test_every_solver_equals_ipopt_on_the_shared_transcription(solver, terminal, control):
    """The one collocation builder solved by fatrop / sqpmethod gives IPOPT's optimum (1e-6 relative).

    Fixed end (OLOPT's Eq. 18) and floating end, with a terminal cost and an input bound active
    on the ramp (|u| <= 24 N < the 25 N hold force): every row kind of the stage layout is
    exercised. Tolerance as in the test above (all three stop at tol = 1e-10; measured: fatrop
    1e-15 relative in J and u, sqp 8e-10 in J and 1e-6 N in u, qrqp's own QP tolerance at the
    active bound).
    """
    sc = Scenario(reference_spec=SHORT)
    opts = {"control_interval": 0.01, "terminal": terminal, "control": control}
    ip = CollocationProblem(sc.tissue, sc.weights, 100, TranscriptionOptions(**opts))
    fast = CollocationProblem(sc.tissue, sc.weights, 100, TranscriptionOptions(**opts, solver=solver))
    ref = ip.reference_samples(sc.reference, 0.4)
    kw = dict(t0=0.4, x_final=(float(ref.points[-1, -1, 0]), 0.0), terminal_weights=(1e3, 10.0), input_limit=24.0)
    a = ip.solve((0.004, 0.01), ref, **kw)
    b = fast.solve((0.004, 0.01), ref, **kw)
    assert b.stats["status"] == "Solve_Succeeded"
    assert a.u.max() >= 24.0 - 1e-6  # the bound is active
    assert abs(a.objective - b.objective) <= 1e-6 * abs(a.objective)
    np.testing.assert_allclose(b.u, a.u, rtol=0, atol=1e-6 * np.abs(a.u).max())
    assert np.all(np.abs(b.x_mesh - a.x_mesh).max(axis=0) <= 1e-6 * np.abs(a.x_mesh).max(axis=0))
    # the multipliers (costates, Eq. 19-22) too: measured 1e-15 (fatrop), 3e-8 (sqp) relative
    assert np.abs(b.costate - a.costate).max() <= 1e-6 * np.abs(a.costate).max()


@pytest.mark.parametrize("t_a", [0.1, 0.005])
def test_a_failed_replan_applies_the_last_plans_continuation(short, monkeypatch, t_a):
    """The 3rd re-plan (t_p = 1 s; t_a = 0.1 s, 10 intervals, or 5 ms, inside an interval) fails:
    by default its window gets the 2nd plan's forces for those samples (that plan reaches on), the
    next re-plan starts cold, and the run ends; with ``replan_fallback=False`` the failure ends it."""
    from graspsim.controllers.optimal import transcription
    from graspsim.controllers.optimal.transcription import sample_plan

    real = transcription.CollocationProblem.solve
    calls, sols = [0], []

    def failing_third(self, *a, **k):
        calls[0] += 1
        if calls[0] == 3:
            raise SolverError("fatrop", "Maximum_Iterations_Exceeded", "forced by the test")
        sol = real(self, *a, **k)
        sols.append(sol)
        return sol

    monkeypatch.setattr(transcription.CollocationProblem, "solve", failing_third)
    with pytest.raises(SolverError, match="forced"):
        run(make("mpc", applied_horizon=t_a, replan_fallback=False), short)
    calls[0], sols[:] = 0, []
    c = make("mpc", applied_horizon=t_a)
    r = run(c, short)
    info = c.info()
    assert info["replan_fallbacks"] == 1 and info["n_solves"] == round(short.reference_spec.t_final / t_a)
    rec = c.solves[2]
    assert rec["replan_fallback"] and rec["status"] == "Maximum_Iterations_Exceeded"
    assert c.solves[3]["warm"] is False and c.solves[4]["warm"] is True
    # the window of the failed re-plan: samples k..k+n-1 of the 2nd plan, made n samples before,
    # that is `phase` samples into its interval j0
    n, k, per = c._n_applied, rec["k"], c._per
    j0, phase = divmod(k - c.solves[1]["k"], per)
    held = sample_plan(c.transcription, sols[1].control[j0:j0 + -(-(phase + n) // per)], per)
    np.testing.assert_array_equal(r.u_cmd[k:k + n], c._uff[k:k + n] + held[phase:phase + n])
    assert (j0, phase) == divmod(n, per)  # one t_a after the 2nd plan: mid-interval for 5 ms
    assert np.isfinite(r.cost.total)
