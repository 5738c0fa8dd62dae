"""The n-state collocation: any tissue model, its values as NLP parameters.

Truths used here, none of them the transcription itself:

* the model's numpy rates (``graspsim.tissues.dynamics.dynamics``) for the symbolic-parameter
  CasADi rates the NLP is made of;
* a problem built for the new values, for a built problem bound to them (no rebuild);
* the feedforward of Eq. 1 on the model (a feasible plan) for the optimum, both measured by
  the runner: no tolerance;
* the plant's own RK4 of the n-state model (``graspsim.tissues.dynamics``, the runner's loop)
  for the trajectory the NLP predicts.

Short reference (ramps of 0.5 s, t_f = 3 s) at a 1-ms sample period to keep them fast.
"""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from graspsim import tissues
from graspsim.controllers import make
from graspsim.controllers.optimal.rti import rti_solver
from graspsim.controllers.optimal.transcription import CollocationProblem, TranscriptionOptions, problem
from graspsim.errors import ConfigError
from graspsim.params import TissueParams
from graspsim.presets import Conventions, Scenario
from graspsim.reference import ReferenceSpec
from graspsim.runner import run
from graspsim.tissues import dynamics as D

SHORT = ReferenceSpec(hold_start=0.5, hold_end=1.5, ramp_down_end=2.0, corner_width=0.15, t_final=3.0)
COARSE = Conventions(sample_period=1e-3)

# hunt-crossley at n = 2: finite curvature at contact (n < 2 is refused, below)
MODELS = {
    "exponential": tissues.make("exponential"),
    "kelvin-voigt": tissues.make("kelvin-voigt", c=0.5),
    "hunt-crossley": tissues.make("hunt-crossley", n=2.0, k=9324.0, lam=2e4),
    "qlv": tissues.make("qlv"),
}


def _scenario(record, **kw) -> Scenario:
    return Scenario(reference_spec=SHORT, conventions=COARSE, plant_tissue=record, model_tissue=record, **kw)


@pytest.mark.parametrize("name", tissues.names())
def test_symbolic_parameter_rates_equal_numpy(name):
    """The NLP's dynamics take the model's packed values, m and d as symbols: on random states and
    values they equal the model's numpy rates (the same scalar functions, so to round-off: 1e-12
    relative, measured ~1e-16)."""
    rng = np.random.default_rng(7)
    rec = MODELS.get(name, tissues.make(name))
    nx = 2 + rec.n_internal
    model = tissues.get(name)
    x, u = ca.SX.sym("x", nx), ca.SX.sym("u")
    prm, m, d = ca.SX.sym("prm", rec.packed().size), ca.SX.sym("m"), ca.SX.sym("d")
    f = ca.Function("f", [x, u, prm, m, d], [D.casadi_rates(model, rec.n_internal, x, u, prm, m, d)])
    for _ in range(20):
        xs = np.concatenate([rng.uniform([-0.02, -0.2], [0.08, 0.2]), rng.uniform(-30, 30, rec.n_internal)])
        us, ms, ds = rng.uniform(-50, 50), rng.uniform(0.5, 4), rng.uniform(0.1, 2)
        want = D.dynamics(xs, us, rec, mass=ms, damping=ds)
        got = np.asarray(f(xs, us, rec.packed(), ms, ds), float).ravel()
        np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-12 * np.abs(want).max())


@pytest.mark.parametrize("case", ["exponential", "qlv"])
def test_new_values_without_rebuild_give_the_plan_of_a_problem_built_for_them(case):
    """``bind`` (and ``problem`` for a second belief of one structure) reuses the built NLP with other
    model values in p; its plan is the plan of a problem built for those values, to the solver's
    tolerance (tol 1e-10 on the scaled problem; measured ~1e-15 relative: the same arithmetic).
    The first belief's plan differs by far more (the values do reach the NLP)."""
    sc = Scenario(reference_spec=SHORT)
    opts = TranscriptionOptions(terminal="free", control="hold", solver="fatrop")
    if case == "exponential":
        a_t, a_m = sc.tissue, None
        b_t, b_m = TissueParams(mass=3.0, damping=0.8, alpha=40.0, beta=12.0), None
    else:
        a_t, a_m = sc.tissue, tissues.make("qlv")
        b_t, b_m = TissueParams(mass=2.5, damping=0.7), tissues.make("qlv", g=(0.4, 0.1), tau=(0.3, 3.0))
    W = sc.task_weights
    built_a = CollocationProblem(a_t, W, 100, opts, model=a_m)
    bound_b = built_a.bind(b_t, b_m)
    built_b = CollocationProblem(b_t, W, 100, opts, model=b_m)
    assert bound_b.solver is built_a.solver and built_b.solver is not built_a.solver
    ref_b = sc.belief_reference if b_t == sc.tissue else type(sc.belief_reference)(SHORT, sc.tissue, b_t)
    ref_a = sc.belief_reference
    x0 = np.r_[0.004, 0.01, np.zeros(built_a.n_internal)]
    want = built_b.solve(x0, built_b.reference_samples(ref_b, 0.4), t0=0.4)
    got = bound_b.solve(x0, bound_b.reference_samples(ref_b, 0.4), t0=0.4)
    other = built_a.solve(x0, built_a.reference_samples(ref_a, 0.4), t0=0.4)
    assert abs(got.objective - want.objective) <= 1e-8 * abs(want.objective)
    scale = np.abs(want.u).max()
    np.testing.assert_allclose(got.u, want.u, rtol=0, atol=1e-8 * scale)
    np.testing.assert_allclose(got.x_mesh, want.x_mesh, rtol=0, atol=1e-8 * np.abs(want.x_mesh).max())
    assert np.abs(other.u - want.u).max() > 1e-3 * scale
    # the structure cache: one built NLP for both beliefs, one view per belief
    pa = problem(a_t, W, 100, opts, a_m)
    pb = problem(b_t, W, 100, opts, b_m)
    assert pa.solver is pb.solver and pa is not pb and problem(b_t, W, 100, opts, b_m) is pb
    assert pb.solve(x0, pb.reference_samples(ref_b, 0.4), t0=0.4).objective == pytest.approx(want.objective, rel=1e-8)


def test_another_structure_is_refused_by_bind():
    sc = Scenario(reference_spec=SHORT)
    pr = problem(sc.tissue, sc.task_weights, 20, TranscriptionOptions())
    with pytest.raises(ConfigError, match="qlv|exponential"):
        pr.bind(sc.tissue, tissues.make("qlv"))
    assert problem(sc.tissue, sc.task_weights, 20, TranscriptionOptions(), tissues.make("qlv")).nx == 4


@pytest.mark.parametrize("name", list(MODELS))
def test_open_loop_never_loses_to_the_feedforward_on_every_model(name):
    """Noise-free with model = truth, J_olopt <= J_feedforward on each model, both measured by the runner.

    The feedforward (Eq. 1 with the model's force along the reference, z_r its internal states
    from rest) tracks the reference and is delta = 0 of OLOPT's NLP (its plan ends at rest on the
    jaw's state; the tissue's internal states are free at t_f): a feasible plan, so the optimum
    costs no more. No tolerance. (Measured: J_olopt / J_ff = 0.985 exponential, 0.913 kelvin-voigt,
    0.717 hunt-crossley, 0.838 qlv.)
    """
    sc = _scenario(MODELS[name])
    J_ff = run(make("feedforward"), sc).cost.total
    J_ol = run(make("olopt"), sc).cost.total
    assert J_ol <= J_ff, f"{name}: J_olopt = {J_ol:.6e} > J_feedforward = {J_ff:.6e}"


def test_a_model_with_infinite_curvature_at_rest_is_refused():
    """hunt-crossley at its default n = 1.5: max(p, 0)^1.5 has infinite curvature at contact, where
    every plan starts; the exact-Hessian solvers would stop on Invalid_Number_Detected. Refused
    before any solve with a ConfigError naming the model."""
    sc = _scenario(tissues.make("hunt-crossley"))
    for name in ("olopt", "mpc"):
        with pytest.raises(ConfigError, match="hunt-crossley"):
            run(make(name), sc)


def test_open_loop_plan_on_a_qlv_belief_tracks_the_qlv_plant():
    """OLOPT planned on the qlv model, applied to the qlv plant (model = truth, noise-free): the
    plant's RK4 follows the NLP's predicted trajectory, internal states included, to the error of
    holding the force over each sample, which is second order in the period.

    Measured at 1 ms / 0.1 ms: 6.5e-7 / 6.5e-9 m, 1.2e-5 / 1.2e-7 m/s, 4e-4 / 4e-6 N in z (z up to
    25 N); allowed 2e-6 m, 4e-5 m/s, 1.5e-3 N at 1 ms, and a fall by more than 50x (dt^2: 100x)
    at 0.1 ms. The runner's J (rectangle rule, O(dt)) is the NLP's to 2.3e-3 / 2.3e-4 relative;
    allowed 1e-2 / 1e-3. An exponential belief's plan on the same plant is off its own
    prediction by 21 mm: the internal states matter.
    """
    rec = tissues.make("qlv")
    errs = []
    for dt, J_tol in ((1e-3, 1e-2), (1e-4, 1e-3)):
        sc = Scenario(reference_spec=SHORT, conventions=Conventions(sample_period=dt), plant_tissue=rec,
                      model_tissue=rec)
        c = make("olopt")
        r = run(c, sc)
        sol = c.solution
        k = np.rint(sol["t_mesh"] / dt).astype(int)
        errs.append(np.abs(r.x[k] - sol["x_mesh"]).max(axis=0))
        J_nlp = c.info()["solver"]["objective"]
        assert abs(r.cost.total - J_nlp) / J_nlp < J_tol
    coarse, fine = errs
    assert coarse[0] < 2e-6 and coarse[1] < 4e-5 and coarse[2:].max() < 1.5e-3
    assert np.all(fine < coarse / 50.0)
    assert np.abs(sol["x_mesh"][:, 2:]).max() > 10.0  # the internal states are exercised (N)
    # the exponential belief on the same plant departs from its own 2-state prediction
    c2 = make("olopt")
    r2 = run(c2, Scenario(reference_spec=SHORT, conventions=COARSE, plant_tissue=rec))
    k = np.rint(c2.solution["t_mesh"] / 1e-3).astype(int)
    assert np.abs(r2.x[k, 0] - c2.solution["x_mesh"][:, 0]).max() > 1e-2


@pytest.mark.parametrize("estimator", ["ekf", "measurement"])
def test_mpc_on_a_qlv_belief_never_loses_to_the_feedforward(estimator):
    """MPC on the qlv model re-planning every 0.25 s (noise-free, model = truth), from the n-state
    EKF's estimate of (x1, x2, z) or from the measured (x1, x2) and its own predicted internal
    states: no worse than the feedforward, a feasible plan of every re-plan (measured 1.403e-4
    with either, against 1.734e-4). No tolerance."""
    sc = _scenario(tissues.make("qlv"))
    J_ff = run(make("feedforward"), sc).cost.total
    c = make("mpc", estimator=estimator, applied_horizon=0.25)
    r = run(c, sc)
    assert c.info()["n_solves"] == 12 and all(len(s["x0"]) == 4 for s in c.solves)
    assert r.cost.total <= J_ff


def test_mpc_on_a_qlv_belief_plain_and_compiled_paths_equal():
    """The n-state EKF law (TABLE_EKF_TISSUE) in both loops, re-planning from its estimate under
    noise: the same numbers, to tests/test_mpc.py's bounds (the two RK4s round differently)."""
    sc = _scenario(tissues.make("qlv")).with_noise(1.0, 2.0, seed=5)
    a = run(make("mpc", applied_horizon=0.5), sc, fast=True)
    b = run(make("mpc", applied_horizon=0.5), sc, fast=False)
    assert a.controller_info["n_solves"] == b.controller_info["n_solves"] == 6
    np.testing.assert_allclose(a.u_cmd, b.u_cmd, rtol=0, atol=1e-8)
    np.testing.assert_allclose(a.x, b.x, rtol=0, atol=1e-10)
    assert abs(a.cost.total - b.cost.total) <= 1e-8 * a.cost.total


def test_rti_on_the_n_state_problem():
    """The RTI (controllers/optimal/rti.py, unchanged but for the state size) on the 4-state qlv NLP, as
    ``tests/test_rti.py`` checks it on the exponential's: the converged point is a fixed point of
    its QP step (measured 3e-11 N; allowed 1e-7 N), and one Gauss-Newton step from the plan
    shifted by one interval, with an estimate error in x and z, lands near the next optimum
    (measured 6.7e-3 N of 15 N, 4.8e-6 relative in J; allowed 2e-2 N and 1e-4), a second step
    contracting linearly (measured a factor 0.055; allowed 0.1)."""
    sc = Scenario(reference_spec=SHORT)
    rec = tissues.make("qlv")
    pr = problem(sc.tissue, sc.task_weights, 100, TranscriptionOptions(solver="fatrop", warm_start=True,
                                                                      control="hold"), rec)
    table = pr.reference_table(sc.belief_reference, 300)
    first = pr.solve(np.zeros(4), table[30:130], t0=0.30)
    x0 = first.x_mesh[1] + np.array([1e-4, 1e-3, 0.01, 0.0])
    start = pr.shift(first.raw, 1)
    truth = pr.solve(x0, table[31:131], t0=0.31, start=start)
    rti = rti_solver(pr)
    assert rti.split_exact
    fixed = rti.solve(x0, table[31:131], t0=0.31, start=truth.raw)
    np.testing.assert_allclose(fixed.u, truth.u, rtol=0, atol=1e-7)
    one = rti.solve(x0, table[31:131], t0=0.31, start=start)
    e1 = np.abs(one.u - truth.u).max()
    assert e1 < 2e-2 and abs(one.objective - truth.objective) / truth.objective < 1e-4
    two = rti.solve(x0, table[31:131], t0=0.31, start=one.raw)
    assert np.abs(two.u - truth.u).max() < 0.1 * e1
