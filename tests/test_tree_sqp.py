"""mpc-robust's Newton SQP on the scenario tree.

Truths we did not write: the tree QP's KKT system solved densely by numpy (for the Riccati
recursion), and IPOPT on the same stacked NLP (for the converged plans).
"""

from __future__ import annotations

import numpy as np
import pytest

from graspsim.controllers import make
from graspsim.controllers.mpc import tree_sqp
from graspsim.presets import Scenario
from graspsim.reference import ReferenceSpec
from graspsim.runner import run

SHORT = ReferenceSpec(hold_start=0.5, hold_end=1.0, ramp_down_end=1.5, corner_width=0.1, t_final=2.0)


def _random_tree_qp(rng, K, S, nx, nu, ns):
    ny = nx + nu
    H = np.empty((K, S, ny, ny))
    for k in range(K):
        for s in range(S):
            M = rng.normal(size=(ny, ny))
            H[k, s] = M @ M.T + 0.5 * np.eye(ny)
    HK = np.empty((S, nx, nx))
    for s in range(S):
        M = rng.normal(size=(nx, nx))
        HK[s] = M @ M.T + 0.5 * np.eye(nx)
    q, qK = rng.normal(size=(K, S, ny)), rng.normal(size=(S, nx))
    Ad = 0.3 * rng.normal(size=(K, S, nx, ny))
    Ad[:, :, :, :nx] -= np.eye(nx)  # z' = (I + noise) z + B u + b: a stable-ish random system
    b = rng.normal(size=(K, S, nx))
    z0 = rng.normal(size=(S, nx))
    t = rng.normal(size=(ns, S, nu))
    t[:, 0] = 0.0
    return H, q, Ad, b, HK, qK, z0, t


def _dense_kkt(H, q, Ad, b, HK, qK, z0, t, ns):
    """The same QP as one dense KKT system: min sum 1/2 y^T H y + q^T y s.t. z_0 = z0,
    z_{k+1} + Ad_k y_k - b_k = 0, u_k^s - u_k^1 = t_k^s (k < ns); multipliers with L = f + lam^T rows."""
    K, S, ny, _ = H.shape
    nx = Ad.shape[2]
    nu = ny - nx
    nw1 = K * ny + nx
    n = S * nw1

    def iz(s, k):
        return s * nw1 + k * ny + np.arange(nx)

    def iu(s, k):
        return s * nw1 + k * ny + nx + np.arange(nu)

    Hm, g = np.zeros((n, n)), np.zeros(n)
    for s in range(S):
        for k in range(K):
            sl = s * nw1 + k * ny + np.arange(ny)
            Hm[np.ix_(sl, sl)] = H[k, s]
            g[sl] = q[k, s]
        Hm[np.ix_(iz(s, K), iz(s, K))] = HK[s]
        g[iz(s, K)] = qK[s]
    rows, rhs, kinds = [], [], []
    for s in range(S):
        for i in range(nx):
            r = np.zeros(n)
            r[iz(s, 0)[i]] = 1.0
            rows.append(r), rhs.append(z0[s, i]), kinds.append(("init", s, 0, i))
        for k in range(K):
            for i in range(nx):
                r = np.zeros(n)
                r[iz(s, k + 1)[i]] = 1.0
                r[s * nw1 + k * ny + np.arange(ny)] += Ad[k, s, i]
                rows.append(r), rhs.append(b[k, s, i]), kinds.append(("cont", s, k, i))
    for s in range(1, S):
        for k in range(ns):
            for j in range(nu):
                r = np.zeros(n)
                r[iu(s, k)[j]], r[iu(0, k)[j]] = 1.0, -1.0
                rows.append(r), rhs.append(t[k, s, j]), kinds.append(("na", s, k, j))
    A = np.array(rows)
    m = A.shape[0]
    kkt = np.block([[Hm, A.T], [A, np.zeros((m, m))]])
    sol = np.linalg.solve(kkt, np.concatenate([-g, rhs]))
    y, lam = sol[:n], sol[n:]
    dz = np.array([[y[iz(s, k)] for s in range(S)] for k in range(K + 1)])
    du = np.array([[y[iu(s, k)] for s in range(S)] for k in range(K)])
    out = {"lam": np.zeros((K, S, nx)), "lam0": np.zeros((S, nx)), "nu": np.zeros((ns, S, nu))}
    for (kind, s, k, i), v in zip(kinds, lam):
        if kind == "init":
            out["lam0"][s, i] = v
        elif kind == "cont":
            out["lam"][k, s, i] = v
        else:
            out["nu"][k, s, i] = v
    return dz, du, out


@pytest.mark.parametrize("K,S,nx,nu,ns", [(6, 3, 2, 1, 2), (5, 2, 2, 3, 5), (4, 4, 3, 2, 1), (5, 1, 2, 1, 3)])
def test_tree_riccati_solves_the_kkt_system(K, S, nx, nu, ns):
    """The recursion's step and multipliers equal numpy's dense solve of the tree QP's KKT system,
    for shared stages none of / part of / all the horizon, one or several controls. Tolerance 1e-9:
    both are direct solves of a system with condition number ~1e4-1e6 (random PD blocks), so they
    agree to ~1e-16 x cond. The plain Python function and the compiled one give the same numbers."""
    rng = np.random.default_rng(K * 100 + S * 10 + ns)
    data = _random_tree_qp(rng, K, S, nx, nu, ns)
    dz_ref, du_ref, mult = _dense_kkt(*data, ns)
    for fn in (tree_sqp._tree_riccati_py, tree_sqp.tree_riccati()):
        dz, du = np.zeros((K + 1, S, nx)), np.zeros((K, S, nu))
        lam, lam0, gu = np.zeros((K, S, nx)), np.zeros((S, nx)), np.zeros((ns, S, nu))
        assert fn(*data, ns, dz, du, lam, lam0, gu)
        np.testing.assert_allclose(dz, dz_ref, rtol=0, atol=1e-9)
        np.testing.assert_allclose(du, du_ref, rtol=0, atol=1e-9)
        np.testing.assert_allclose(lam, mult["lam"], rtol=0, atol=1e-9)
        np.testing.assert_allclose(lam0, mult["lam0"], rtol=0, atol=1e-9)
        if S > 1:  # the non-anticipativity rows' multipliers: nu^s = -gu^s; and sum_s gu^s = 0
            np.testing.assert_allclose(-gu[:, 1:], mult["nu"][:, 1:], rtol=0, atol=1e-9)
            np.testing.assert_allclose(gu.sum(axis=1), 0.0, rtol=0, atol=1e-9)


def test_riccati_refuses_an_indefinite_stage():
    """A stage whose reduced Hessian Huu is not positive definite: the recursion says False (the tree
    then goes to IPOPT) rather than returning a saddle point."""
    rng = np.random.default_rng(3)
    H, q, Ad, b, HK, qK, z0, t = _random_tree_qp(rng, 4, 2, 2, 1, 2)
    H[1, 0, 2, 2] = H[1, 1, 2, 2] = -1e3
    out = (np.zeros((5, 2, 2)), np.zeros((4, 2, 1)), np.zeros((4, 2, 2)), np.zeros((2, 2)), np.zeros((2, 2, 1)))
    assert tree_sqp._tree_riccati_py(H, q, Ad, b, HK, qK, z0, t, 2, *out) is False


@pytest.fixture(scope="module")
def noisy_short():
    return Scenario(reference_spec=SHORT).with_noise(5.0, 5.0, seed=3)


def test_sqp_plans_equal_ipopts_on_the_stacked_nlp(noisy_short):
    """The 3 x 3 tree on a 2-s grasp at 5 %/5 %, re-planning every 0.1 s (10 of 100 intervals shared):
    every warm re-plan by Newton SQP (step <= 1e-5, the point then within ~1e-12 of the optimum) and
    by IPOPT (tol 1e-10 on the scaled problem). The closed loops' J agree to 1e-8 relative and the
    applied forces to 1e-6 N (measured 5e-16 and ~1e-10 N): the two solve one NLP to its optimum."""
    sqp = make("mpc-robust", applied_horizon=0.1)
    r_sqp = run(sqp, noisy_short, fast=False)
    ipo = make("mpc-robust", applied_horizon=0.1, tree_solver="ipopt")
    r_ipo = run(ipo, noisy_short, fast=False)
    info = sqp.info()
    assert info["sqp_solves"] == len(sqp.solves) - 1 == 19  # every re-plan but the first (cold, IPOPT)
    assert ipo.info()["sqp_solves"] == 0
    assert r_sqp.cost.total == pytest.approx(r_ipo.cost.total, rel=1e-8)
    assert max(float(np.max(np.abs(p - q))) for p, q in zip(sqp.plans, ipo.plans)) <= 1e-6
    assert max(s["iterations"] for s in sqp.solves[1:]) <= 8


def test_sqp_that_fails_goes_to_ipopt(noisy_short, monkeypatch):
    """A re-plan whose SQP gives up (None: indefinite QP, no convergence) is solved by IPOPT from the
    same start, flagged ``sqp_failed``: the run is then IPOPT's, to the same 1e-8."""
    monkeypatch.setattr(tree_sqp.TreeSQP, "solve", lambda self, args, ref, t0: None)
    # the position-only state EKF: its estimates give three warm IPOPT re-plans after the first; with
    # the velocity the second re-plan's tree IPOPT stalls and goes to the nominal fallback, whose
    # start has no multipliers to try SQP from
    opts = {"applied_horizon": 0.5, "ekf.use_velocity": False}
    c = make("mpc-robust", **opts)
    r = run(c, noisy_short, fast=False)
    assert [s.get("sqp_failed", False) for s in c.solves] == [False, True, True, True]
    assert c.info()["sqp_solves"] == 0
    ref = run(make("mpc-robust", tree_solver="ipopt", **opts), noisy_short, fast=False)
    assert r.cost.total == pytest.approx(ref.cost.total, rel=1e-8)
