"""The optimal open loop (Sec. IV-C): collocation against Pontryagin's conditions and the indirect BVP.

Most checks use a short reference (ramps of 0.5 s, t_f = 3 s) to keep them fast.
The direct solution holds the control on intervals of h; the indirect one has a
continuous control. Their differences are therefore set by the mesh, and the
tolerances below come from measuring them at h = 10 ms and 5 ms (about 2x margin)
together with the convergence order (errors fall at least ~h^1.5 when h halves).
"""

from __future__ import annotations

import numpy as np
import pytest

from graspsim.controllers import make
from graspsim.controllers.olopt import clear_cache, pontryagin_residual, solve_open_loop, solve_pontryagin_bvp
from graspsim.controllers.transcription import TranscriptionOptions
from graspsim.errors import SolverError
from graspsim.presets import Conventions, Scenario
from graspsim.reference import ReferenceSpec
from graspsim.runner import run

SHORT = ReferenceSpec(hold_start=0.5, hold_end=1.5, ramp_down_end=2.0, corner_width=0.15, t_final=3.0)


@pytest.fixture(scope="module")
def short():
    return Scenario(reference_spec=SHORT)


@pytest.fixture(scope="module")
def bvp(short):
    return solve_pontryagin_bvp(short, nodes=601, tol=1e-8)


@pytest.fixture(scope="module")
def direct(short):
    return {
        h: solve_open_loop(short, options=TranscriptionOptions(control_interval=h, terminal="fixed"))
        for h in (0.01, 0.005)
    }


def test_costates_from_multipliers_satisfy_eq23(direct, short):
    """Eq. 23 from the NLP multipliers: u_k = sum_j B_j (u_r - lambda2/(2 rho m))(t_kj).

    This is the stationarity of the NLP Lagrangian in u_k once lambda = mu / B is
    a faithful scaling of the multipliers; it holds to IPOPT's tolerance (1e-10 on
    the scaled problem: ~1e-9 N), far below the 2 N size of u - u_r.
    """
    for sol in direct.values():
        r = pontryagin_residual(sol, short)
        assert r["scale"] > 1.0
        assert r["interval"] < 1e-7
        # Pointwise it holds up to the variation of u* within one interval (O(h)).
        assert r["pointwise"] < 0.5 * r["scale"]


def test_collocation_agrees_with_indirect_bvp(direct, bvp):
    """Direct (collocation) and indirect (solve_bvp on Eq. 19-23) solutions agree, to the mesh.

    Measured at h = 5 ms: |x1| 2.7e-7 m, |x2| 1.4e-4 m/s, interval-mean u 0.024 N,
    lambda1 0.2 %, J 0.45 % above the BVP's (piecewise-constant controls are a subset
    of the continuous ones, so the direct J can only lie above, up to quadrature error).
    """
    err = {}
    for h, sol in direct.items():
        xb, lb, ub = bvp(sol.t_colloc.ravel())
        xb = xb.reshape(sol.x_colloc.shape)
        lb = lb.reshape(sol.costate.shape)
        ub = ub.reshape(sol.t_colloc.shape)
        e_x = np.abs(sol.x_colloc - xb).max(axis=(0, 1))
        e_u = np.abs(sol.u - (ub * sol.weights).sum(axis=1)).max()
        e_l1 = np.abs(sol.costate[..., 0] - lb[..., 0]).max() / np.abs(lb[..., 0]).max()
        err[h] = (e_x[0], e_x[1], e_u, e_l1)
        assert sol.objective >= bvp.objective * (1 - 1e-4)
    e1, e2, eu, el = err[0.005]
    assert e1 < 1e-6 and e2 < 3e-4 and eu < 0.05 and el < 0.005
    assert (direct[0.005].objective - bvp.objective) / bvp.objective < 0.01
    # convergence: halving h cuts every error by more than 2
    for coarse, fine in zip(err[0.01], err[0.005]):
        assert fine < coarse / 2.0


def test_simulated_cost_equals_collocation_objective(short):
    """Applying the table at 0.1 ms on the RK4 plant gives J of the NLP's quadrature.

    The plant integrates the same held forces (RK4 error ~1e-12); the rectangle rule
    at 0.1 ms against the order-5 collocation quadrature differs by O(dt/h) of the
    samples near the corners: 1e-3 relative.
    """
    c = make("olopt", control_interval=0.005)
    r = run(c, short)
    J_nlp = c.info()["solver"]["objective"]
    assert abs(r.cost.total - J_nlp) / J_nlp < 1e-3
    assert np.abs(r.x[-1]).max() < 1e-5  # x(t_f) = 0, Eq. 18


def test_plain_and_compiled_paths_equal(short):
    """Same table, same law function, same plant: the two paths agree to round-off.

    The commands are identical (the same table); the states differ by ~1e-16 m
    because the compiled RK4 (LLVM) and the Python RK4 may round differently.
    """
    sc = Scenario(reference_spec=SHORT, conventions=Conventions(sample_period=1e-3)).with_noise(1.0, 1.0, seed=3)
    a = run(make("olopt"), sc, fast=True)
    b = run(make("olopt"), sc, fast=False)
    np.testing.assert_array_equal(a.u_cmd, b.u_cmd)
    np.testing.assert_allclose(a.x, b.x, rtol=1e-12, atol=1e-15)
    assert abs(a.cost.total - b.cost.total) <= 1e-12 * a.cost.total


def test_ode_and_mujoco_agree(short):
    """MuJoCo with the per-stage tissue callback is the same RK4: states agree to ~round-off."""
    sc = Scenario(reference_spec=SHORT, conventions=Conventions(sample_period=1e-3))
    a = run(make("olopt"), sc, backend="ode")
    b = run(make("olopt"), sc, backend="mujoco")
    assert np.abs(a.x - b.x).max() < 1e-9
    assert abs(a.cost.total - b.cost.total) / a.cost.total < 1e-6


def test_cache_in_memory_and_on_disk(short, tmp_path):
    clear_cache()
    c = make("olopt", cache_dir=str(tmp_path))
    c.reset(short)
    assert c.info()["solver"]["cached"] is False
    table = c._table.copy()
    c.reset(short)
    assert c.info()["solver"]["cached"] is True
    clear_cache()
    d = make("olopt", cache_dir=str(tmp_path))
    d.reset(short)  # from the .npz file
    assert d.info()["solver"]["cached"] is True
    np.testing.assert_array_equal(d._table, table)
    assert len(list(tmp_path.glob("olopt-*.npz"))) == 1


def test_not_converged_raises_solver_error(short):
    clear_cache()
    with pytest.raises(SolverError) as exc:
        make("olopt", max_iter=1).reset(short)
    assert "Maximum_Iterations_Exceeded" in exc.value.status


def test_input_limit_is_respected(short):
    """With |u| <= 24 N (below the 25 N hold force) the plan stays inside the bound."""
    free = solve_open_loop(short, options=TranscriptionOptions(terminal="fixed"))
    assert free.u.max() > 24.0
    lim = solve_open_loop(short, options=TranscriptionOptions(terminal="fixed"), input_limit=24.0)
    assert lim.u.max() <= 24.0 + 1e-6
    assert lim.objective > free.objective


@pytest.mark.slow
def test_paper_open_loop_converges_to_the_indirect_optimum():
    """Paper problem (t_f = 20 s): J of the held-force optimum falls towards the BVP's as h shrinks.

    Measured: 6.719e-7 (20 ms), 5.113e-7 (10 ms), 4.860e-7 (5 ms); BVP 4.788e-7.
    (The paper reports 6.931e-7, above the continuous optimum.)
    """
    sc = Scenario()
    Jb = solve_pontryagin_bvp(sc).objective
    J = [solve_open_loop(sc, options=TranscriptionOptions(control_interval=h, terminal="fixed")).objective
         for h in (0.02, 0.01, 0.005)]
    print(f"\nOLOPT J(h=20, 10, 5 ms) = {J}, BVP J = {Jb:.4e}")
    assert J[0] > J[1] > J[2] > Jb * (1 - 1e-4)
    assert (J[2] - Jb) / Jb < 0.02
