"""Newton SQP on a scenario tree, one condensed QP per step solved by a tree Riccati recursion.

:class:`~graspsim.controllers.mpc.robust.ScenarioTree` stacks S copies of MPC's collocation NLP
(Eq. 12 with J of Eq. 4 and the dynamics of Eq. 3, one per tissue model) that share the force
on the first ``n_shared`` intervals. IPOPT on the stacked NLP factors one sparse KKT matrix of
S x 902 variables per iteration (~27 ms at S = 9). Here each step is built from the single
problem's pieces instead:

* **linearisation**, per scenario: the exact Hessian of the Lagrangian, the gradient and the
  constraint Jacobian of its NLP at its part of the point, condensed (the collocation states
  eliminated interval by interval, :class:`~graspsim.controllers.optimal.condensing.CondensedQP`): stage blocks
  H_k (Q, S, R), q_k (q, r) and the continuity rows z_{k+1} = A_k z_k + B_k u_k + b_k, nx = 2
  states and nu control values per stage. Every scenario's problem is the same NLP bound to
  other model values (:meth:`CollocationProblem.bind`), so one set of CasADi functions serves
  all S;
* **the tree QP**: minimise sum_s of the scenarios' quadratic models subject to their
  dynamics from the same initial-state step and to non-anticipativity, u_k^s = v_k + t_k^s at
  the shared stages k < n_shared (t^1 = 0, t^s the rows' residual: the step keeps the shared
  force shared). It is solved exactly by the Riccati recursion of the stacked system: beyond
  the shared stages the scenarios are independent (a recursion per scenario, 2 x 2); at the
  shared stages the state is every scenario's (2 S) and the control the one shared v_k (nu),
  B = [B_k^1; ..; B_k^S], R = sum_s R_k^s, S = [S_k^1 .. S_k^S], P_{n_shared} = diag(P^s)::

      Huu = R + B^T P' B,  Huz = S + B^T P' A,  hu = r + B^T (P' b + p'),
      K = -Huu^{-1} Huz,  k = -Huu^{-1} hu,  P = Q + A^T P' A + Huz^T K,  p = q + A^T (P' b + p') + Huz^T k;

  forward: u = K z + k, z' = A z + B u + b; the continuity rows' multipliers
  lambda_k = -(P_{k+1} z_{k+1} + p_{k+1}), the initial state's -(P_0 z_0 + p_0), and the
  non-anticipativity rows' from stationarity in u^s: nu^s = -(R^s u^s + S^s z^s + r^s - B^sT lambda^s);
* **recovery**, per scenario: the collocation states' step and multipliers
  (:meth:`CondensedQP.hpipm_functions`), the full step w+ = w + dw with the QP's multipliers.

The recursion is compiled (numba, cached as graspsim's loops are). With the exact Hessian the
steps converge quadratically; a Huu that is not positive definite (a non-convex QP far from a
solution) or a non-finite step ends the SQP with None, and the tree falls back to IPOPT.
``tests/test_mpc_adaptive.py`` checks the converged plan against IPOPT on the same stacked NLP.
"""

from __future__ import annotations

import threading
import time as _time

import casadi as ca
import numpy as np
from numba.extending import register_jitable

from graspsim.controllers.optimal.condensing import PIVOT_MIN, CondensedQP

_KERNEL = None


@register_jitable
def _solve_spd(M, X, n, m):
    """X <- M^{-1} X for a symmetric positive definite M (n x n, overwritten by its Cholesky factor),
    X n x m; False if M is not positive definite. Loops: the matrices are a few entries wide."""
    for j in range(n):
        d = M[j, j]
        for c in range(j):
            d -= M[j, c] * M[j, c]
        if not d > 0.0:
            return False
        M[j, j] = np.sqrt(d)
        for i in range(j + 1, n):
            v = M[i, j]
            for c in range(j):
                v -= M[i, c] * M[j, c]
            M[i, j] = v / M[j, j]
    for col in range(m):
        for i in range(n):
            v = X[i, col]
            for c in range(i):
                v -= M[i, c] * X[c, col]
            X[i, col] = v / M[i, i]
        for i in range(n - 1, -1, -1):
            v = X[i, col]
            for c in range(i + 1, n):
                v -= M[c, i] * X[c, col]
            X[i, col] = v / M[i, i]
    return True


def _tree_riccati_py(H, q, Ad, b, HK, qK, z0, t, ns, dz, du, lam, lam0, gu):
    """The tree QP's Riccati recursion (module docstring); writes dz, du, lam, lam0, gu; False if a
    Huu is not positive definite.

    H (K, S, ny, ny), q (K, S, ny), Ad (K, S, nx, ny) = [-A, -B] of z' + Ad y + c = 0, b = -c
    (K, S, nx), HK (S, nx, nx), qK (S, nx), z0 (S, nx), t (ns, S, nu) (t[:, 0] = 0); outputs
    dz (K+1, S, nx), du (K, S, nu), lam (K, S, nx), lam0 (S, nx), gu (ns, S, nu). Written as loops
    over the entries (2 x 2 blocks: a BLAS call each would cost more than its arithmetic); at the
    shared stages A is block diagonal, so P' A and A^T (P' A) cost N^2 nx, not N^3.
    """
    K, S, ny = H.shape[0], H.shape[1], H.shape[2]
    nx = Ad.shape[2]
    nu = ny - nx
    N = S * nx
    ns = min(ns, K)
    # cost-to-go: per scenario beyond the shared stages, stacked (N) at and before them
    Ps = np.zeros((K + 1, S, nx, nx))
    ps = np.zeros((K + 1, S, nx))
    Ks = np.zeros((K, S, nu, nx))
    ks = np.zeros((K, S, nu))
    Pc = np.zeros((ns + 1, N, N))
    pc = np.zeros((ns + 1, N))
    Kc = np.zeros((ns, nu, N))
    kc = np.zeros((ns, nu))
    Ps[K] = HK
    ps[K] = qK
    PA = np.zeros((N, N))
    PB = np.zeros((N, nu))
    Pb = np.zeros(N)
    bb = np.zeros(N)
    M = np.zeros((nu, nu))
    X = np.zeros((nu, N + 1))
    for k in range(K - 1, ns - 1, -1):
        for s in range(S):
            for i in range(nx):
                for j in range(nx):
                    v = 0.0
                    for l in range(nx):
                        v -= Ps[k + 1, s, i, l] * Ad[k, s, l, j]
                    PA[i, j] = v
                for j in range(nu):
                    v = 0.0
                    for l in range(nx):
                        v -= Ps[k + 1, s, i, l] * Ad[k, s, l, nx + j]
                    PB[i, j] = v
                v = ps[k + 1, s, i]
                for l in range(nx):
                    v += Ps[k + 1, s, i, l] * b[k, s, l]
                Pb[i] = v
            for i in range(nu):  # M = Huu, X = [Huz, hu]
                for j in range(nu):
                    v = H[k, s, nx + i, nx + j]
                    for l in range(nx):
                        v -= Ad[k, s, l, nx + i] * PB[l, j]
                    M[i, j] = v
                for j in range(nx):
                    v = H[k, s, nx + i, j]
                    for l in range(nx):
                        v -= Ad[k, s, l, nx + i] * PA[l, j]
                    X[i, j] = v
                v = q[k, s, nx + i]
                for l in range(nx):
                    v -= Ad[k, s, l, nx + i] * Pb[l]
                X[i, nx] = v
            hz = X[:, :nx].copy()
            if not _solve_spd(M, X, nu, nx + 1):
                return False
            for i in range(nu):
                for j in range(nx):
                    Ks[k, s, i, j] = -X[i, j]
                ks[k, s, i] = -X[i, nx]
            for i in range(nx):
                for j in range(nx):
                    v = H[k, s, i, j]
                    for l in range(nx):
                        v -= Ad[k, s, l, i] * PA[l, j]
                    for m in range(nu):
                        v -= hz[m, i] * X[m, j]
                    Ps[k, s, i, j] = v
                v = q[k, s, i]
                for l in range(nx):
                    v -= Ad[k, s, l, i] * Pb[l]
                for m in range(nu):
                    v -= hz[m, i] * X[m, nx]
                ps[k, s, i] = v
            for i in range(nx):
                for j in range(i):
                    v = 0.5 * (Ps[k, s, i, j] + Ps[k, s, j, i])
                    Ps[k, s, i, j] = v
                    Ps[k, s, j, i] = v
    if ns > 0:
        for s in range(S):
            for i in range(nx):
                pc[ns, s * nx + i] = ps[ns, s, i]
                for j in range(nx):
                    Pc[ns, s * nx + i, s * nx + j] = Ps[ns, s, i, j]
    for k in range(ns - 1, -1, -1):
        Pn = Pc[k + 1]
        for s in range(S):  # b + B t, per scenario
            for i in range(nx):
                v = b[k, s, i]
                for j in range(nu):
                    v -= Ad[k, s, i, nx + j] * t[k, s, j]
                bb[s * nx + i] = v
        for r in range(N):  # P' A (A block diagonal), P' B (B stacked), P' bb + p'
            for s in range(S):
                for j in range(nx):
                    v = 0.0
                    for l in range(nx):
                        v -= Pn[r, s * nx + l] * Ad[k, s, l, j]
                    PA[r, s * nx + j] = v
            for j in range(nu):
                v = 0.0
                for s in range(S):
                    for l in range(nx):
                        v -= Pn[r, s * nx + l] * Ad[k, s, l, nx + j]
                PB[r, j] = v
            v = pc[k + 1, r]
            for c in range(N):
                v += Pn[r, c] * bb[c]
            Pb[r] = v
        for i in range(nu):
            for j in range(nu):
                v = 0.0
                for s in range(S):
                    v += H[k, s, nx + i, nx + j]
                    for l in range(nx):
                        v -= Ad[k, s, l, nx + i] * PB[s * nx + l, j]
                M[i, j] = v
            for c in range(N):  # Huz = S + B^T P' A
                s, j = c // nx, c % nx
                v = H[k, s, nx + i, j]
                for s2 in range(S):
                    for l in range(nx):
                        v -= Ad[k, s2, l, nx + i] * PA[s2 * nx + l, c]
                X[i, c] = v
            v = 0.0  # hu = sum_s (r^s + R^s t^s) + B^T Pb
            for s in range(S):
                v += q[k, s, nx + i]
                for j in range(nu):
                    v += H[k, s, nx + i, nx + j] * t[k, s, j]
                for l in range(nx):
                    v -= Ad[k, s, l, nx + i] * Pb[s * nx + l]
            X[i, N] = v
        hz = X[:, :N].copy()
        if not _solve_spd(M, X, nu, N + 1):
            return False
        for i in range(nu):
            for c in range(N):
                Kc[k, i, c] = -X[i, c]
            kc[k, i] = -X[i, N]
        for r in range(N):  # P = Q + A^T P' A + Huz^T K;  p = q + S^T t + A^T Pb + Huz^T k
            s, i = r // nx, r % nx
            for c in range(N):
                s2, j = c // nx, c % nx
                v = H[k, s, i, j] if s2 == s else 0.0
                for l in range(nx):
                    v -= Ad[k, s, l, i] * PA[s * nx + l, c]
                for m in range(nu):
                    v -= hz[m, r] * X[m, c]
                Pc[k, r, c] = v
            v = q[k, s, i]
            for m in range(nu):
                v += H[k, s, nx + m, i] * t[k, s, m]
            for l in range(nx):
                v -= Ad[k, s, l, i] * Pb[s * nx + l]
            for m in range(nu):
                v -= hz[m, r] * X[m, N]
            pc[k, r] = v
        for r in range(N):
            for c in range(r):
                v = 0.5 * (Pc[k, r, c] + Pc[k, c, r])
                Pc[k, r, c] = v
                Pc[k, c, r] = v
    # ---- forward ----
    for s in range(S):
        for i in range(nx):
            dz[0, s, i] = z0[s, i]
    for s in range(S):
        for i in range(nx):
            v = 0.0
            if ns > 0:
                v = pc[0, s * nx + i]
                for c in range(N):
                    v += Pc[0, s * nx + i, c] * dz[0, c // nx, c % nx]
            else:
                v = ps[0, s, i]
                for j in range(nx):
                    v += Ps[0, s, i, j] * z0[s, j]
            lam0[s, i] = -v
    for k in range(K):
        for s in range(S):
            for i in range(nu):
                if k < ns:
                    v = kc[k, i] + t[k, s, i]
                    for c in range(N):
                        v += Kc[k, i, c] * dz[k, c // nx, c % nx]
                else:
                    v = ks[k, s, i]
                    for j in range(nx):
                        v += Ks[k, s, i, j] * dz[k, s, j]
                du[k, s, i] = v
            for i in range(nx):
                v = b[k, s, i]
                for j in range(nx):
                    v -= Ad[k, s, i, j] * dz[k, s, j]
                for j in range(nu):
                    v -= Ad[k, s, i, nx + j] * du[k, s, j]
                dz[k + 1, s, i] = v
        for s in range(S):
            for i in range(nx):
                if k + 1 < ns:
                    v = pc[k + 1, s * nx + i]
                    for c in range(N):
                        v += Pc[k + 1, s * nx + i, c] * dz[k + 1, c // nx, c % nx]
                else:
                    v = ps[k + 1, s, i]
                    for j in range(nx):
                        v += Ps[k + 1, s, i, j] * dz[k + 1, s, j]
                lam[k, s, i] = -v
        if k < ns:
            for s in range(S):
                for i in range(nu):
                    v = q[k, s, nx + i]
                    for j in range(nu):
                        v += H[k, s, nx + i, nx + j] * du[k, s, j]
                    for j in range(nx):
                        v += H[k, s, nx + i, j] * dz[k, s, j]
                    for l in range(nx):
                        v += Ad[k, s, l, nx + i] * lam[k, s, l]
                    gu[k, s, i] = v
    return True


def tree_riccati():
    """The compiled :func:`_tree_riccati_py` (built on first use, cached on disk as graspsim's loops)."""
    global _KERNEL
    if _KERNEL is None:
        from numba import njit

        from graspsim import jitcache

        jitcache.install()
        _KERNEL = njit(cache=True)(_tree_riccati_py)
    return _KERNEL


class _Calls:
    """One thread's buffered calls of the scenario functions (one per scenario: each owns its memory)."""

    def __init__(self, sqp: "TreeSQP") -> None:
        from graspsim.controllers.optimal.rti import _BufferedCall

        S = sqp.S
        self.prep = [_BufferedCall(sqp._prep) for _ in range(S)]
        self.rec = [_BufferedCall(sqp._rec) for _ in range(S)]
        self.general = [_BufferedCall(sqp._general) for _ in range(S)]
        self.objective = _BufferedCall(sqp._objective)


class TreeSQP:
    """Newton SQP steps on a :class:`~graspsim.controllers.mpc.robust.ScenarioTree` (the module docstring).

    :meth:`solve` (x0, the tree's windows, its arguments) iterates from ``start`` until the
    largest step of the scaled variables is <= ``tol`` (quadratic convergence: the point then
    lies within ~1e-2 tol^2 of the optimum, measured) or returns None after ``max_iter`` steps,
    on a non-positive-definite QP, a small collocation pivot or a non-finite step.
    """

    def __init__(self, tree, *, tol: float = 1e-5, max_iter: int = 15) -> None:
        self.tree, self.tol, self.max_iter = tree, float(tol), int(max_iter)
        pr = tree.problems[0]
        if any(p.nlp is not pr.nlp for p in tree.problems):
            raise ValueError("TreeSQP: every scenario must be the same NLP bound to other values")
        self.S, self.K, self.nx, self.nu = tree.S, pr.K, pr.nx, pr.nu
        nlp = pr.nlp
        w, p, f, g = nlp["x"], nlp["p"], nlp["f"], nlp["g"]
        lam = ca.SX.sym("lam_g", g.shape[0])
        H = ca.hessian(f + ca.dot(lam, g), w)[0]
        cq = CondensedQP(pr, w, p, lam, H, ca.gradient(f, w), ca.jacobian(g, w), g)
        if not cq.riccati_available():
            raise ValueError("TreeSQP: the scenario problems may have no constraint rows but the initial state")
        self._prep, self._rec = cq.hpipm_functions()
        self._general = cq.general
        self._objective = ca.Function("tree_objective", [w, p], [f])
        self.cq = cq
        K, nx, nu = self.K, self.nx, self.nu
        ny = nx + nu
        # where each output's nonzeros go in the stage arrays
        hr, hc = (np.asarray(a) for a in cq.Hc.sparsity().get_triplet())
        stage = np.minimum(hr // ny, K)
        i, j = hr - stage * ny, hc - stage * ny
        inner = stage < K
        self._h_in, self._h_K = np.flatnonzero(inner), np.flatnonzero(~inner)
        self._h_idx = np.ravel_multi_index((stage[inner], i[inner], j[inner]), (K, ny, ny))
        self._hK_idx = np.ravel_multi_index((i[~inner], j[~inner]), (nx, nx))
        ar, ac = (np.asarray(a) for a in cq.Ac.sparsity().get_triplet())
        dyn = cq.dynamic_rows.reshape(K, nx)
        rstage = -np.ones(cq.nrc, int)
        rloc = np.zeros(cq.nrc, int)
        rstage[dyn.ravel()] = np.repeat(np.arange(K), nx)
        rloc[dyn.ravel()] = np.tile(np.arange(nx), K)
        on_dyn = rstage[ar] >= 0
        cstage = ac // ny
        own = on_dyn & (cstage == rstage[ar])  # Ad: the stage's own y_k
        self._a_own = np.flatnonzero(own)
        self._a_idx = np.ravel_multi_index((rstage[ar[own]], rloc[ar[own]], ac[own] - cstage[own] * ny), (K, nx, ny))
        self._dyn = dyn
        self._gen = cq.general_rows  # the initial-state rows (riccati_available)
        self._v_z = np.r_[[np.arange(k * ny, k * ny + nx) for k in range(K + 1)]]  # (K+1, nx) in v
        self._v_u = np.r_[[np.arange(k * ny + nx, (k + 1) * ny) for k in range(K)]]  # (K, nu) in v
        self._local = threading.local()
        self._kernel = tree_riccati()  # compiled (or loaded from the cache) with the tree, not in its first solve

    def _calls(self) -> _Calls:
        c = getattr(self._local, "c", None)
        if c is None:
            c = self._local.c = _Calls(self)
        return c

    def solve(self, args: dict, ref, t0: float):
        """Steps from ``args["x0"]`` (with ``lam_g0``) on the stacked NLP's ``args``; the tree's solution or None."""
        tree, S, K, nx, nu = self.tree, self.S, self.K, self.nx, self.nu
        ns = tree.n_shared
        kernel = self._kernel
        calls = self._calls()
        t_start = _time.perf_counter()
        steps = []
        p = args["p"]
        n1 = tree.np1 - nx
        ps = [np.concatenate([p[:nx], p[nx + s * n1: nx + (s + 1) * n1]]) for s in range(S)]
        C = p[nx + S * n1:].reshape(S - 1, ns, nu) if S > 1 else np.zeros((0, ns, nu))
        pw, pg = tree.perm_w, tree.perm_g
        iu0 = tree.problems[0]._iU[:ns]  # (ns, nu) in a scenario's w
        w = np.array(args["x0"], float)
        lam_g = np.array(args["lam_g0"], float)
        lam_x = np.zeros(tree.nw)
        H = np.zeros((S, K * (nx + nu) ** 2))
        HK = np.zeros((S, nx * nx))
        q = np.zeros((S, K, nx + nu))
        qK = np.zeros((S, nx))
        Ad = np.zeros((S, K * nx * (nx + nu)))
        b = np.zeros((S, K, nx))
        z0 = np.zeros((S, nx))
        t = np.zeros((ns, S, nu))
        dz, du = np.zeros((K + 1, S, nx)), np.zeros((K, S, nu))
        lam, lam0, gu = np.zeros((K, S, nx)), np.zeros((S, nx)), np.zeros((ns, S, nu))
        for it in range(1, self.max_iter + 1):
            ws = [w[pw[s]] for s in range(S)]
            for s in range(S):
                io = calls.prep[s]
                io.set(0, ws[s])
                io.set(1, ps[s])
                io.set(2, lam_g[pg[s]])
                io.call()
                if not io.out_named("pivot_min")[0] >= PIVOT_MIN:
                    return None
                h, gq, a, bc = (io.out_named(n) for n in ("h", "g", "a", "b"))
                H[s, self._h_idx] = h[self._h_in]
                HK[s, self._hK_idx] = h[self._h_K]
                qv = gq[self._v_u.ravel()].reshape(K, nu)
                q[s, :, :nx], q[s, :, nx:] = gq[self._v_z[:K].ravel()].reshape(K, nx), qv
                qK[s] = gq[self._v_z[K]]
                Ad[s, self._a_idx] = a[self._a_own]
                b[s] = bc[self._dyn]
                ge = calls.general[s]
                ge.set(0, ws[s])
                ge.set(1, ps[s])
                ge.call()
                z0[s] = -ge.out[0]  # dz_0 = -(initial-state rows' residual)
            for s in range(1, S):  # the non-anticipativity residual: the step restores u^s - u^1 = c^s
                t[:, s] = C[s - 1] - (ws[s][iu0] - ws[0][iu0])
            Hs = H.reshape(S, K, nx + nu, nx + nu).transpose(1, 0, 2, 3).copy()
            Ads = Ad.reshape(S, K, nx, nx + nu).transpose(1, 0, 2, 3).copy()
            try:
                ok = kernel(Hs, q.transpose(1, 0, 2).copy(), Ads, b.transpose(1, 0, 2).copy(),
                            HK.reshape(S, nx, nx), qK, z0, t, ns, dz, du, lam, lam0, gu)
            except np.linalg.LinAlgError:
                ok = False
            if not ok:
                return None
            step = 0.0
            for s in range(S):
                dv = np.empty(self.cq.nv)
                dv[self._v_z.ravel()] = dz[:, s].ravel()
                dv[self._v_u.ravel()] = du[:, s].ravel()
                la = np.empty(self.cq.nrc)
                la[self._dyn] = lam[:, s]
                la[self._gen] = lam0[s]
                rc = calls.rec[s]
                rc.set(0, calls.prep[s].out_named("aux"))
                rc.set(1, dv)
                rc.set(2, la)
                rc.set(3, 0.0)
                rc.call()
                dw = rc.out[0]
                step = max(step, float(np.max(np.abs(dw))))
                w[pw[s]] += dw
                lam_g[pg[s]] = rc.out[1]
            if S > 1:  # non-anticipativity: nu^s = -(the stationarity of u^s without it)
                lam_g[tree._ina] = -gu[:, 1:]
            if not np.isfinite(step):
                return None
            steps.append(step)
            if step <= self.tol:
                break
        else:
            return None
        f = 0.0
        ob = calls.objective
        for s in range(S):
            ob.set(0, w[pw[s]])
            ob.set(1, ps[s])
            ob.call()
            f += tree.weights[s] * float(ob.out[0][0])
        stats = {"status": "Solve_Succeeded", "success": True, "iterations": it, "steps": steps,
                 "wall_time": _time.perf_counter() - t_start,
                 "scenarios": S, "method": "sqp"}
        return tree.solution(w, lam_g, lam_x, f, ref, t0, stats)
