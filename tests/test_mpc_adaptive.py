"""mpc-adaptive and mpc-robust.

Truths we did not write: ``mpc``'s own plan (a scenario tree of equal scenarios is S copies of
its NLP), the plant's parameters (the joint EKF's estimates must cover them), and the plain
Python loop (the compiled law must reproduce it).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from graspsim.cli import main
from graspsim.controllers import make
from graspsim.controllers.mpc.robust import MAX_SCENARIOS, scenario_grid, task_feasible_scenarios
from graspsim.errors import ConfigError
from graspsim.experiments.mismatch import cell_scenario
from graspsim.params import TissueParams
from graspsim.presets import Scenario
from graspsim.reference import ReferenceSpec
from graspsim.runner import run

SHORT = ReferenceSpec(hold_start=0.5, hold_end=1.0, ramp_down_end=1.5, corner_width=0.1, t_final=2.0)
TRUTH = TissueParams(alpha=60.0)
MODEL = TissueParams(alpha=25.0)


def test_robust_with_equal_scenarios_is_mpc():
    """Three scenarios equal to the belief: the tree is three copies of mpc's NLP, one optimum.

    mpc by IPOPT to tol = 1e-10 on the scaled problem (objective J/rho ~ 1), the tree's warm
    re-plans by Newton SQP (step <= 1e-5, quadratic convergence): J to 1e-9 relative, the plans'
    forces to 1e-7 N (measured: 2e-13, 1e-10 N with IPOPT on the tree). At 5 %/5 % noise, so the
    re-plans start from the EKF's noisy estimates, re-planning every 0.1 s (10 shared intervals).
    """
    sc = Scenario(reference_spec=SHORT).with_noise(5.0, 5.0, seed=1)
    a = make("mpc", applied_horizon=0.1, solver="ipopt")
    ra = run(a, sc, fast=False)
    b = make("mpc-robust", applied_horizon=0.1, scenarios=((1, 1), (1, 1), (1, 1)))
    rb = run(b, sc, fast=False)
    assert rb.cost.total == pytest.approx(ra.cost.total, rel=1e-9)
    assert len(a.plans) == len(b.plans) == 20
    assert max(float(np.max(np.abs(p - q))) for p, q in zip(a.plans, b.plans)) <= 1e-7
    assert b.info()["scenarios"] == [[1.0, 1.0]] * 3
    assert b.info()["sqp_solves"] == 19  # every warm re-plan


def test_robust_grid_and_bad_input():
    """The default grid is 3 x 3 factors 0.5, 1, 2, the belief first; 0 or > 50 scenarios are refused."""
    g = scenario_grid()
    assert len(g) == 9 and g[0] == pytest.approx((1.0, 1.0))
    assert sorted({round(a, 12) for a, _ in g}) == [0.5, 1.0, 2.0]
    with pytest.raises(ConfigError, match="scenarios"):
        make("mpc-robust", scenario_points=8)  # 64 scenarios
    with pytest.raises(ConfigError, match="scenarios"):
        make("mpc-robust", scenarios=())
    assert len(scenario_grid(points=7)) == 49 <= MAX_SCENARIOS
    with pytest.raises(ConfigError, match="scenario_scale"):
        make("mpc-robust", scenario_scale=(2.0, 0.5))


@pytest.mark.parametrize("name", ["mpc-adaptive", "mpc-robust"])
def test_exponential_only_controllers_name_the_believed_model_they_refuse(name):
    """mpc-adaptive learns and mpc-robust scales the exponential law's alpha, beta: another believed
    law is refused with a ConfigError that names it, before any work."""
    from graspsim import tissues

    sc = Scenario(reference_spec=SHORT, model_tissue=tissues.make("qlv"))
    with pytest.raises(ConfigError, match=r"model_tissue: got 'qlv'.*exponential model"):
        make(name).reset(sc)


def test_robust_cli_refuses_too_many_scenarios(tmp_path, capsys):
    """Exit 2 with one line naming the count and what is allowed, writing nothing."""
    out = tmp_path / "out"
    code = main(["run", "--controller", "mpc-robust", "--set", "scenario_points=8", "--out", str(out)])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2
    assert len(err) == 1 and "64" in err[0] and "1..50" in err[0]
    assert not out.exists()


def test_robust_single_true_scenario_tracks_like_the_known_model():
    """One scenario at the truth's alpha (2.4 x 25 = 60 N), measured state: the plan is mpc's on the truth.

    Noise-free the only difference is the plan's model; the known-model mpc's J is the truth here
    (the same NLP, IPOPT against fatrop at tol 1e-10: 1e-8 relative).
    """
    sc = Scenario(reference_spec=SHORT, tissue=TRUTH, model=MODEL)
    known = run(make("mpc", applied_horizon=0.1, estimator="measurement"), Scenario(reference_spec=SHORT, tissue=TRUTH),
                fast=False)
    rob = run(make("mpc-robust", applied_horizon=0.1, estimator="measurement", scenarios=((2.4, 1.0),)), sc, fast=False)
    assert rob.cost.total == pytest.approx(known.cost.total, rel=1e-8)


@pytest.mark.parametrize("noise", [0.0, 5.0])
def test_adaptive_with_the_true_model_is_close_to_mpc(noise):
    """Model = truth: mpc-adaptive plans on the joint EKF's estimate, which starts at the truth.

    It differs from mpc by (1) the estimator of x0 (the joint EKF carries the parameters'
    uncertainty, a prior of 0.7 in ln alpha, ln beta, so its gain on x differs) and (2) the plan's
    model error, the estimate's transient. (2) is checked on its own: at the end the estimates are
    within 3 of their own sigma of the truth. The J tolerance, 25 %, is a margin over the measured
    (J_adaptive / J_mpc = 0.91 at 5 %/5 %, seed 1; the estimate's relative error over the run is
    ~2 sigma_ln ~ 10 %, which moves the hold force by as much), not a derived bound.
    """
    sc = Scenario(reference_spec=SHORT, tissue=TRUTH).with_noise(noise, noise, seed=1)
    ref = run(make("mpc", applied_horizon=0.1), sc, fast=False)
    ctrl = make("mpc-adaptive", applied_horizon=0.1)
    ad = run(ctrl, sc, fast=False)
    e = ad.controller_info["estimates"]
    assert abs(math.log(e["alpha"] / TRUTH.alpha)) <= 3 * e["log_sigma"]["alpha"] + 1e-9
    assert abs(math.log(e["beta"] / TRUTH.beta)) <= 3 * e["log_sigma"]["beta"] + 1e-9
    assert ad.cost.total == pytest.approx(ref.cost.total, rel=0.25)


def test_adaptive_learns_and_beats_the_nominal_mpc():
    """Truth alpha 60, model 25, 5 %/5 % noise: the EKF's estimate ends within 3 sigma of 60 N, and
    re-planning on it costs less than a tenth of mpc's plan on the wrong model (measured 1/84).
    The first plan is on the belief (the filter starts there; exp(ln 25) to round-off)."""
    sc = Scenario(reference_spec=SHORT, tissue=TRUTH, model=MODEL).with_noise(5.0, 5.0, seed=1)
    nominal = run(make("mpc", applied_horizon=0.1), sc, fast=False)
    ctrl = make("mpc-adaptive", applied_horizon=0.1)
    ad = run(ctrl, sc, fast=False)
    e = ad.controller_info["estimates"]
    assert abs(math.log(e["alpha"] / TRUTH.alpha)) <= 3 * e["log_sigma"]["alpha"]
    assert ad.cost.total < 0.1 * nominal.cost.total
    models = [s["model"]["alpha"] for s in ctrl.info()["solves"]]
    assert models[0] == pytest.approx(MODEL.alpha, rel=1e-12) and (
        abs(models[-1] - TRUTH.alpha) < abs(models[0] - TRUTH.alpha)
    )


def test_adaptive_fast_path_equals_plain_path():
    """The compiled law (TABLE_IDENT) against the plain loop: test_runner's bound, 1e-12 of scale."""
    sc = Scenario(reference_spec=SHORT, tissue=TRUTH, model=MODEL).with_noise(5.0, 5.0, seed=11)
    fast = run(make("mpc-adaptive", applied_horizon=0.25), sc, fast=True)
    plain = run(make("mpc-adaptive", applied_horizon=0.25), sc, fast=False)
    rel = 1e-12
    assert np.max(np.abs(fast.x - plain.x)) <= rel * np.max(np.abs(fast.x))
    assert np.max(np.abs(fast.u_cmd - plain.u_cmd)) <= rel * np.max(np.abs(fast.u_cmd))
    assert fast.cost.total == pytest.approx(plain.cost.total, rel=rel)
    assert fast.controller_info["estimates"]["alpha"] == pytest.approx(
        plain.controller_info["estimates"]["alpha"], rel=1e-12)


class _Stalling:
    """A tree solver that answers as IPOPT does when it stalls: its iterate, success False."""

    def __init__(self, solver):
        self.solver = solver

    def __call__(self, **kw):
        return self.solver(**kw)

    def stats(self):
        return dict(self.solver.stats(), success=False, return_status="Search_Direction_Becomes_Too_Small")


def test_robust_tree_that_stalls_falls_back_to_the_nominal_plan(short, monkeypatch):
    """A re-plan whose tree IPOPT does not solve: with ``tree_fallback=False`` the run ends in that
    SolverError; by default the re-plan is planned on the nominal scenario alone (counted), so a
    tree of the belief alone that stalls at every re-plan is ``mpc`` on IPOPT, each plan solved
    cold: J equal to IPOPT's tolerance (tol 1e-10 on the scaled objective, J/rho ~ 1: 1e-8)."""
    from graspsim.controllers.mpc import robust as mpc_robust
    from graspsim.errors import SolverError

    real = mpc_robust._nlpsol
    monkeypatch.setattr(mpc_robust, "_nlpsol", lambda *a, **k: _Stalling(real(*a, **k)))
    mpc_robust._TREES.clear()
    try:
        sc = short.with_noise(5.0, 5.0, seed=11)
        with pytest.raises(SolverError, match="scenario tree"):
            run(make("mpc-robust", scenarios=((1.0, 1.0),), tree_fallback=False), sc)
        c = make("mpc-robust", scenarios=((1.0, 1.0),))
        r = run(c, sc)
        info = c.info()
        assert info["tree_fallbacks"] == len(c.solves) == math.ceil(short.reference_spec.t_final / c.applied_horizon)
        ref = run(make("mpc", solver="ipopt", warm_start="none"), sc)
        assert r.cost.total == pytest.approx(ref.cost.total, rel=1e-8)
    finally:
        mpc_robust._TREES.clear()
    with pytest.raises(ConfigError, match="tree_fallback"):
        make("mpc-robust", tree_fallback="maybe")


@pytest.mark.slow
def test_robust_tree_plans_the_whole_paper_grasp():
    """The real case (20 s, 5 %/5 %, seed 2), where IPOPT alone once stalled on the 3 x 3 tree: the
    tree's Newton SQP (IPOPT as its fallback) plans every one of the 20 intervals, the nominal
    fallback (tested on a forced stall above) is not needed, and the grasp ends with a finite J."""
    sc = Scenario().with_noise(5.0, 5.0, 2)
    c = make("mpc-robust")
    r = run(c, sc)
    assert len(c.solves) == 20 and c.info()["tree_fallbacks"] == 0
    assert math.isfinite(r.cost.total) and r.cost.total > 0


def test_task_feasible_scenarios_are_those_that_hold_the_reference_within_the_limit():
    """On the liver at its own hold depth, e^(beta p) = 2 exactly (25 (2 - 1) = 25 N, half the 50-N
    peak force), so scenario (a, b) holds with 25 a (2^b - 1) N by Eq. 5: (1, 2) needs 75 N and
    (2, 2) 150 N, dropped; (2, 1) needs exactly the 50-N limit, kept (the 1e-9 tolerance is for the
    grid's factors, exp(log 2) to an ulp); the belief stays first. On the 0.33 x tissue's hold
    depth (0.28 m) every scenario needs more than the limit, the softest, (0.5, 0.5), 90 N: it is
    kept alone."""
    liver = TissueParams()
    grid = scenario_grid()
    keep, dropped = task_feasible_scenarios(grid, liver, math.log(2.0) / liver.beta, 50.0)
    need = {g: 25.0 * g[0] * (2.0 ** g[1] - 1.0) for g in grid}
    assert keep[0] == grid[0] and (round(keep[0][0], 12), round(keep[0][1], 12)) == (1.0, 1.0)
    assert sorted(keep) == sorted(g for g in grid if need[g] <= 50.0 + 1e-6)
    assert sorted((round(a, 9), round(b, 9)) for a, b in dropped) == [(1.0, 2.0), (2.0, 2.0)]
    soft = Scenario(tissue=TissueParams(alpha=0.33 * 25.0, beta=0.33 * 15.0), model=liver)
    keep, dropped = task_feasible_scenarios(grid, liver, soft.reference.hold_position, 50.0)
    assert [(round(a, 9), round(b, 9)) for a, b in keep] == [(0.5, 0.5)] and len(dropped) == 8


def test_robust_tree_on_soft_tissue_keeps_the_feasible_scenarios_and_converges():
    """Tissue at 0.57 x the belief's alpha and beta (the soft side of the mismatch map): at its hold
    depth the 3 x 3 grid's scenarios need 18..1700 N to hold the reference (Eq. 5). With all nine
    (``task_feasible=False``) this very run fell back to the nominal plan at each of its 3 warm
    re-plans and diverged, in 49 s (measured, not run here). Kept are the two within the 50-N
    limit, (1, 0.5) nearest the belief first: every warm re-plan is then a converged Newton SQP
    and none falls back."""
    sc = cell_scenario(Scenario(reference_spec=SHORT), 0.57, 0.57).with_noise(5.0, 5.0, seed=0)
    c = make("mpc-robust", applied_horizon=0.5)
    r = run(c, sc, fast=False)
    info = c.info()
    assert [(round(a, 9), round(b, 9)) for a, b in info["scenarios"]] == [(1.0, 0.5), (0.5, 0.5)]
    assert len(info["scenarios_dropped"]) == 7
    assert info["tree_fallbacks"] == 0 and info["sqp_solves"] == len(c.solves) - 1 == 3
    assert math.isfinite(r.cost.total)
    with pytest.raises(ConfigError, match="task_feasible"):
        make("mpc-robust", task_feasible="yes")


def test_adaptive_windows_from_the_kinematic_tables_equal_the_sampled_reference():
    """A re-plan's window and feedforward on the current model, from the run's x_r tables and
    Eq. 5 / Eq. 1 on the model, equal sampling the reference anew on that model (the path used
    before; times differ only by round-off, (j + i + tau) h against j h + (i + tau) h): 1e-12 in
    m, m/s and N is round-off at these magnitudes (<= 0.1 m, <= 100 N)."""
    from dataclasses import replace

    from graspsim.controllers.feedback.feedforward import feedforward_force

    sc = Scenario(reference_spec=SHORT, tissue=TRUTH, model=MODEL).with_noise(5.0, 5.0, seed=2)
    c = make("mpc-adaptive", applied_horizon=0.1)
    run(c, sc, fast=False)
    assert c._model.alpha != MODEL.alpha  # the last plan's model is a learned one
    for k in (0, 3000, 12000, 19000):
        fast = c._ref_window(k)
        slow = c._problem.reference_samples(c._cur_reference, k * c._dt)
        np.testing.assert_allclose(fast.points, slow.points, rtol=0, atol=1e-12)
        np.testing.assert_allclose(fast.mesh, slow.mesh, rtol=0, atol=1e-12)
    k0, k1 = 15000, 16000  # one re-plan's applied samples (t_a = 0.1 s)
    c._update_model(k0, np.array([0.0, 0.0]))
    np.testing.assert_allclose(c._uff[k0:k1], feedforward_force(replace(c._reference, model=c._model), c._t_mid[k0:k1]),
                               rtol=0, atol=1e-12)
