"""The RTI's QP with the collocation states eliminated per interval, and its Riccati solution.

One real-time iteration (:mod:`graspsim.controllers.optimal.rti`) solves the QP of the collocation
NLP of :class:`~graspsim.controllers.optimal.transcription.CollocationProblem` (Eq. 12 with J of
Eq. 4, the dynamics of Eq. 3) linearised at the guess w::

    min_dw  1/2 dw^T H dw + grad^T dw   s.t.  g + A dw = 0,  lbx - w <= dw <= ubx - w.

Per interval k its variables are the mesh state z_k (nx), the control values u_k (nu) and
the collocation states zc_k (nc = nx d); its rows the continuity ("dynamics", nx) and the
collocation equations (nc) of the interval, plus the initial-state (and a fixed end's) rows.
Solved as it stands, each stage carries nu + nc "controls".

**Condensing.** The linearised collocation rows of interval k,

    G_y dy_k + G_c dzc_k + c_k = 0,     y_k = (z_k, u_k),

fix dzc_k given dy_k (G_c, nc x nc, is the interval's collocation matrix: the Lagrange
differentiation matrix of the scheme, less h df/dz at the points): dzc_k = E_k dy_k + e_k with
[E_k e_k] = -G_c^{-1} [G_y c_k]. Substituted into the objective and the continuity rows
(a local linear solve per interval), they leave a QP in (z_k, u_k) alone: nx states and nu
controls per stage, the stage blocks

    H_k = H_yy + H_yc E + E^T H_cy + E^T H_cc E,   q_k = grad_y + E^T grad_c + (H_yc + E^T H_cc) e,
    continuity: F_n dz_{k+1} + (F_y + F_c E) dy_k + (r_k + F_c e) = 0.

It has the same solution (an exact elimination). After the solve, dzc_k is recovered from the
formula and the multipliers of the collocation rows from the full QP's stationarity in dzc_k,
mu_k = -G_c^{-T} (H_cy dy_k + H_cc dzc_k + grad_c + F_c^T lambda_k); the other rows' multipliers
are the condensed QP's own (the same rows). ``tests/test_rti.py`` checks the step against the
uncondensed QP.

G_c is factored as L U without pivoting, written out in CasADi SX once for one interval on
dense symbols (:func:`_interval_functions`) and inlined on each interval's blocks, where
CasADi's symbolic evaluation drops the structural and constant zeros again (of G_c's 36
entries at d = 3, nx = 2, 24 are non-zero and 21 constant): about half the instructions of
``casadi.solve``'s QR (measured 515 against 892 for E, 643 against 1195 for the transposed
solve). The scheme's differentiation matrix factors stably without pivoting (growth <= 1.45
for Radau and Legendre, d <= 9; smallest pivot >= 0.12 of its largest entry), and h df/dz
perturbs it little at the mesh intervals in use; each preparation returns the smallest
|pivot| (below :data:`PIVOT_MIN` the RTI solves the uncondensed QP instead).

Cost (MPC's problem, K = 100, d = 3, held correction; one CasADi SX function call each):
the preparation ~90,000 instructions (the linearisation itself ~11,000), the Riccati forward
pass with the recovery ~25,000. Measured on a 2-core EPYC virtual machine: 0.55 and 0.086 ms
in CasADi's virtual machine, 0.05 and 0.006-0.010 ms as compiled C
(:mod:`graspsim.controllers.optimal.codegen`).

**Riccati.** Without inequality bounds (the default unconstrained force) the condensed QP is
an equality-constrained linear-quadratic problem, z_{k+1} = A_k z_k + B_k u_k + b_k, z_0 = z0bar,
which the backward Riccati recursion solves exactly in one pass (the textbook dynamic
programme, V_k(z) = 1/2 z^T P_k z + p_k^T z)::

    Huu = R + B^T P' B,  Huz = S + B^T P' A,  hu = r + B^T (P' b + p'),
    K = -Huu^{-1} Huz,   k = -Huu^{-1} hu,
    P = Q + A^T P' A + Huz^T K,   p = q + A^T (P' b + p') + Huz^T k.

The backward pass does not depend on x0: it belongs to the preparation, and the feedback is
the forward pass u_k = K_k z_k + k_k (and the multipliers lambda_k = -(P_{k+1} z_{k+1} + p_{k+1})
of the continuity rows, lambda_0 = -(P_0 z_0 + p_0) of the initial-state rows).
"""

from __future__ import annotations

import casadi as ca
import numpy as np

PIVOT_MIN = 1e-8
"""Smallest |pivot| of the collocation matrices' LU below which a preparation is not condensed."""


# ---------------------------------------------------------------------- symbolic LU (SX)
def _zero(e: ca.SX) -> bool:
    """A structural or constant zero entry."""
    return e.nnz() == 0 or e.is_zero()


def sx_lu(M: ca.SX):
    """LU of a square SX matrix without pivoting, skipping zeros: (multipliers {(i, k): l_ik}, U rows, pivots)."""
    n = M.shape[0]
    a = [[ca.SX(M[i, j]) for j in range(n)] for i in range(n)]
    low = {}
    for k in range(n):
        for i in range(k + 1, n):
            if _zero(a[i][k]):
                continue
            lik = a[i][k] / a[k][k]
            low[(i, k)] = lik
            for j in range(k + 1, n):
                if not _zero(a[k][j]):
                    a[i][j] = a[i][j] - lik * a[k][j]
    return low, a, [a[k][k] for k in range(n)]


def sx_lu_solve(lu, B: ca.SX, *, transpose: bool = False) -> ca.SX:
    """X with M X = B (or M^T X = B) for the factors ``lu`` of :func:`sx_lu`."""
    low, U, _ = lu
    n, m = len(U), B.shape[1]
    y = [[ca.SX(B[i, j]) for j in range(m)] for i in range(n)]
    if not transpose:  # L y = B (unit lower), then U x = y
        for k in range(n):
            for i in range(k + 1, n):
                lik = low.get((i, k))
                if lik is not None:
                    for j in range(m):
                        if not _zero(y[k][j]):
                            y[i][j] = y[i][j] - lik * y[k][j]
        for i in reversed(range(n)):
            for j in range(m):
                s = y[i][j]
                for c in range(i + 1, n):
                    if not _zero(U[i][c]) and not _zero(y[c][j]):
                        s = s - U[i][c] * y[c][j]
                y[i][j] = s / U[i][i]
    else:  # U^T y = B, then L^T x = y
        for i in range(n):
            for j in range(m):
                s = y[i][j]
                for r in range(i):
                    if not _zero(U[r][i]) and not _zero(y[r][j]):
                        s = s - U[r][i] * y[r][j]
                y[i][j] = s / U[i][i]
        for k in reversed(range(n)):
            for i in range(k + 1, n):
                lik = low.get((i, k))
                if lik is not None:
                    for j in range(m):
                        if not _zero(y[i][j]):
                            y[k][j] = y[k][j] - lik * y[i][j]
    return ca.vertcat(*[ca.horzcat(*row) for row in y])


def _ints(a) -> list[int]:
    return [int(i) for i in np.ravel(a)]


class _Pack:
    """SX matrices passed from one Function to another as one data vector of their non-constant nonzeros.

    :meth:`add` records a matrix (its sparsity, constants and which nonzeros vary) and returns
    a token; :attr:`parts` are the varying nonzeros (the producing Function's output);
    :meth:`rebuild` makes the matrix again from a symbol of that vector, with its constants and
    structural zeros in place (so the consuming Function skips them too).
    """

    def __init__(self) -> None:
        self.parts: list = []
        self.n = 0

    def add(self, M) -> tuple:
        M = ca.SX(M)
        vals = [M.nz[i] for i in range(M.nnz())]
        var = [i for i, v in enumerate(vals) if not v.is_constant()]
        self.parts += [vals[i] for i in var]
        tok = (M.sparsity(), vals, var, self.n)
        self.n += len(var)
        return tok

    def add_lu(self, lu) -> tuple:
        low, U, _ = lu
        n = len(U)
        keys = list(low)
        return (keys, n, self.add(ca.vertcat(*[low[k] for k in keys]) if keys else ca.SX(0, 1)),
                self.add(ca.vertcat(*[U[i][j] for i in range(n) for j in range(i, n)])))

    def vector(self) -> ca.SX:
        return ca.vertcat(*self.parts) if self.parts else ca.SX(0, 1)

    @staticmethod
    def rebuild(tok: tuple, data: ca.SX) -> ca.SX:
        sp, vals, var, off = tok
        ent = list(vals)
        for j, i in enumerate(var):
            ent[i] = data[off + j]
        return ca.SX(sp, ca.vertcat(*ent)) if ent else ca.SX(sp)

    @classmethod
    def rebuild_lu(cls, tok: tuple, data: ca.SX):
        keys, n, tl, tu = tok
        lv, uv = cls.rebuild(tl, data), cls.rebuild(tu, data)
        low = {k: ca.SX(lv[i]) for i, k in enumerate(keys)}
        U = [[ca.SX(0) for _ in range(n)] for _ in range(n)]
        m = 0
        for i in range(n):
            for j in range(i, n):
                U[i][j] = ca.SX(uv[m])
                m += 1
        return low, U, [U[i][i] for i in range(n)]


def _interval_functions(nx: int, nu: int, nc: int) -> tuple[ca.Function, ca.Function]:
    """(condense, recover) of one interval on dense symbolic blocks, for inlining per interval.

    condense(G_c, G_y, c, F_c, F_y, r, H_yy, H_yc, H_cc, grad_y, grad_c) ->
    (H_k, q_k, Ad, c_k, E, e, L, U, pivots) (the module docstring; L and U the strict lower and
    the upper triangle of G_c's factors, row by row); recover(E, e, L, U, H_cy, H_cc, F_c, grad_c,
    dy, lambda) -> (dzc, mu). Called on an interval's actual (sparse, partly constant) blocks,
    CasADi's symbolic evaluation drops the zero and constant operations again.
    """
    ny = nx + nu
    Gc, Gy, c = ca.SX.sym("Gc", nc, nc), ca.SX.sym("Gy", nc, ny), ca.SX.sym("c", nc)
    Fc, Fy, r = ca.SX.sym("Fc", nx, nc), ca.SX.sym("Fy", nx, ny), ca.SX.sym("r", nx)
    Hyy, Hyc, Hcc = ca.SX.sym("Hyy", ny, ny), ca.SX.sym("Hyc", ny, nc), ca.SX.sym("Hcc", nc, nc)
    gy, gc = ca.SX.sym("gy", ny), ca.SX.sym("gc", nc)
    lu = sx_lu(Gc)
    X = -sx_lu_solve(lu, ca.horzcat(Gy, c))
    E, e = X[:, :ny], X[:, ny]
    HccE = ca.mtimes(Hcc, E)
    HycE = ca.mtimes(Hyc, E)
    Hk = Hyy + HycE + HycE.T + ca.mtimes(E.T, HccE)
    qk = gy + ca.mtimes(E.T, gc) + ca.mtimes(Hyc + HccE.T, e)
    Ad = Fy + ca.mtimes(Fc, E)
    ck = r + ca.mtimes(Fc, e)
    low, U, piv = lu
    lower = [(i, k) for i in range(nc) for k in range(i)]
    Lv = ca.vertcat(*[low.get(ik, ca.SX(0)) for ik in lower]) if lower else ca.SX(0, 1)
    Uv = ca.vertcat(*[U[i][j] for i in range(nc) for j in range(i, nc)])
    condense = ca.Function("interval_condense", [Gc, Gy, c, Fc, Fy, r, Hyy, Hyc, Hcc, gy, gc],
                           [Hk, qk, Ad, ck, E, e, Lv, Uv, ca.vertcat(*piv)])
    E_, e_ = ca.SX.sym("E", nc, ny), ca.SX.sym("e", nc)
    L_, U_ = ca.SX.sym("L", Lv.numel()), ca.SX.sym("U", Uv.numel())
    Hcy_, Hcc_ = ca.SX.sym("Hcy", nc, ny), ca.SX.sym("Hcc", nc, nc)
    Fc_, gc_ = ca.SX.sym("Fc", nx, nc), ca.SX.sym("gc", nc)
    dy, lk = ca.SX.sym("dy", ny), ca.SX.sym("lam", nx)
    lu_ = ({ik: L_[m] for m, ik in enumerate(lower)}, [[None] * nc for _ in range(nc)], None)
    m = 0
    for i in range(nc):
        for j in range(i, nc):
            lu_[1][i][j] = U_[m]
            m += 1
    dc = ca.mtimes(E_, dy) + e_
    v = ca.mtimes(Hcy_, dy) + ca.mtimes(Hcc_, dc) + gc_ + ca.mtimes(Fc_.T, lk)
    mu = -sx_lu_solve(lu_, v, transpose=True)
    recover = ca.Function("interval_recover", [E_, e_, L_, U_, Hcy_, Hcc_, Fc_, gc_, dy, lk], [dc, mu])
    return condense, recover


def _riccati_functions(nx: int, nu: int) -> tuple[ca.Function, ca.Function]:
    """(backward, forward) of one stage of the Riccati recursion (the module docstring), for inlining.

    backward(P', p', H_k, q_k, Ad, c_k) -> (K, k, A, B, b, P, p); forward(K, k, A, B, b, P', p', z)
    -> (u, z', lambda) with lambda = -(P' z' + p') the multiplier of the continuity rows.
    """
    ny = nx + nu
    Pn, pn = ca.SX.sym("Pn", nx, nx), ca.SX.sym("pn", nx)
    Hk, qk, Ad, ck = ca.SX.sym("H", ny, ny), ca.SX.sym("q", ny), ca.SX.sym("Ad", nx, ny), ca.SX.sym("c", nx)
    Q, S, R = Hk[:nx, :nx], Hk[nx:, :nx], Hk[nx:, nx:]
    q, r = qk[:nx], qk[nx:]
    Am, Bm, b = -Ad[:, :nx], -Ad[:, nx:], -ck
    PA, PB = ca.mtimes(Pn, Am), ca.mtimes(Pn, Bm)
    Pb = ca.mtimes(Pn, b) + pn
    Huu = R + ca.mtimes(Bm.T, PB)
    Huz = S + ca.mtimes(Bm.T, PA)
    hu = r + ca.mtimes(Bm.T, Pb)
    G = -sx_lu_solve(sx_lu(Huu), ca.horzcat(Huz, hu))
    Kk, kk = G[:, :nx], G[:, nx]
    P = Q + ca.mtimes(Am.T, PA) + ca.mtimes(Huz.T, Kk)
    P = 0.5 * (P + P.T)
    p = q + ca.mtimes(Am.T, Pb) + ca.mtimes(Huz.T, kk)
    backward = ca.Function("riccati_backward", [Pn, pn, Hk, qk, Ad, ck], [Kk, kk, Am, Bm, b, P, p])
    K_, k_ = ca.SX.sym("K", nu, nx), ca.SX.sym("k", nu)
    A_, B_, b_ = ca.SX.sym("A", nx, nx), ca.SX.sym("B", nx, nu), ca.SX.sym("b", nx)
    z = ca.SX.sym("z", nx)
    u = ca.mtimes(K_, z) + k_
    zn = ca.mtimes(A_, z) + ca.mtimes(B_, u) + b_
    forward = ca.Function("riccati_forward", [K_, k_, A_, B_, b_, Pn, pn, z], [u, zn, -(ca.mtimes(Pn, zn) + pn)])
    return backward, forward


class CondensedQP:
    """The condensed QP of a :class:`CollocationProblem`'s RTI step, as CasADi Functions.

    Built from the NLP's symbolic Hessian ``H``, objective gradient ``grad``, constraint
    Jacobian ``A`` and constraints ``g`` in the variables ``w`` (parameters ``p``, constraint
    multipliers ``lam``), and the problem's stage layout (``_iZ``, ``_iU``, ``_iZC``, ``_igk``,
    ``_igc``: nx, nu and nc are read from them). Raises ValueError if the NLP does not have the
    multi-stage structure condensing needs (checked on the sparsity patterns).

    The condensed variables are v = [z_0, u_0, z_1, u_1, ..., z_K] (:attr:`v_full`: their
    indices in w), its rows per stage the continuity rows, then the stage's other ("general")
    rows (:attr:`row_full`: their indices in g); :attr:`structure` gives HPIPM's N, nx, nu, ng.
    """

    def __init__(self, problem, w: ca.SX, p: ca.SX, lam: ca.SX, H: ca.SX, grad: ca.SX, A: ca.SX, g: ca.SX) -> None:
        K = problem.K
        iZ, iU, iZC = np.asarray(problem._iZ), np.asarray(problem._iU), np.asarray(problem._iZC)
        igk, igc = np.asarray(problem._igk), np.asarray(problem._igc)
        nx, nu, nc = iZ.shape[1], iU.shape[1], iZC.shape[1]
        nw, ng = int(w.numel()), int(g.numel())
        self.K, self.nx, self.nu, self.nc, self.nw, self.ng = K, nx, nu, nc, nw, ng
        if igc.shape != (K, nc) or igk.shape != (K, nx):
            raise ValueError("condensing: one collocation row per collocation state "
                             "and nx continuity rows per interval")

        # ---- stage of every variable and row; the structure condensing relies on ----
        vstage = np.full(nw, -1)
        for k in range(K):
            vstage[iZ[k]] = vstage[iU[k]] = vstage[iZC[k]] = k
        vstage[iZ[K]] = K
        if (vstage < 0).any():
            raise ValueError("condensing: a variable outside the stage layout")
        is_c = np.zeros(nw, bool)
        is_c[iZC.ravel()] = True
        hr, hc = (np.asarray(a) for a in H.sparsity().get_triplet())
        if (vstage[hr] != vstage[hc]).any():
            raise ValueError("condensing: the Hessian couples two stages")
        ar, ac = (np.asarray(a) for a in A.sparsity().get_triplet())
        kind = np.zeros(ng, int)  # 0 general, 1 continuity, 2 collocation
        rstage = np.full(ng, -1)
        kind[igk.ravel()], kind[igc.ravel()] = 1, 2
        rstage[igk.ravel()] = np.repeat(np.arange(K), nx)
        rstage[igc.ravel()] = np.repeat(np.arange(K), nc)
        coll = kind[ar] == 2
        if (vstage[ac[coll]] != rstage[ar[coll]]).any():
            raise ValueError("condensing: a collocation row reaches outside its interval")
        cont = kind[ar] == 1
        ok = vstage[ac[cont]] == rstage[ar[cont]]
        nxt = (vstage[ac[cont]] == rstage[ar[cont]] + 1) & ~is_c[ac[cont]] & np.isin(ac[cont], iZ[1:].ravel())
        if not (ok | nxt).all():
            raise ValueError("condensing: a continuity row reaches beyond its interval and the next mesh state")
        general = np.flatnonzero(kind == 0)
        gstage = np.zeros(ng, int)
        for r in general:
            cols = ac[ar == r]
            if is_c[cols].any() or (cols.size and vstage[cols].min() != vstage[cols].max()):
                raise ValueError(f"condensing: constraint row {r} couples stages or collocation states")
            gstage[r] = vstage[cols].min() if cols.size else 0

        # ---- condensed layout ----
        y_idx = [np.r_[iZ[k], iU[k]] for k in range(K)] + [iZ[K]]
        self.v_full = np.concatenate(y_idx)
        """(nv,) index in w of each condensed variable."""
        nv = self.v_full.size
        vpos = -np.ones(nw, int)
        vpos[self.v_full] = np.arange(nv)
        rows, ngs = [], []
        for k in range(K + 1):
            gk = general[gstage[general] == k]
            rows += ([igk[k]] if k < K else []) + [gk]
            ngs.append(int(gk.size))
        self.row_full = np.concatenate(rows).astype(int)
        """(nrc,) index in g of each condensed row."""
        nrc = self.row_full.size
        self.general_rows = np.flatnonzero(kind[self.row_full] == 0)
        """Positions of the general rows (initial state, fixed end) among the condensed rows."""
        self.dynamic_rows = np.flatnonzero(kind[self.row_full] == 1)
        self.zc_full = iZC.ravel().copy()
        self._coll = igc.copy()
        self.structure = {"N": K, "nx": [nx] * (K + 1), "nu": [nu] * K + [0], "ng": ngs}
        self.nv, self.nrc = nv, nrc

        # ---- per stage: eliminate the collocation states ----
        condense, self._recover_interval = _interval_functions(nx, nu, nc)
        Hc_blocks, qc, pivots = [], [], []
        Ac = ca.SX(nrc, nv)
        cd = ca.SX(nrc, 1)  # constant part of each condensed continuity row
        self._stages = []
        self._aux = aux = _Pack()  # what the recovery needs from the preparation
        self._rec = []
        rpos = {int(r): i for i, r in enumerate(self.row_full)}
        for k in range(K):
            iy, ic, rc, rk = _ints(y_idx[k]), _ints(iZC[k]), _ints(igc[k]), _ints(igk[k])
            inext = _ints(iZ[k + 1])
            Fn = A[rk, inext]
            if not Fn.is_constant() or np.max(np.abs(np.array(ca.DM(Fn)) - np.eye(nx))) > 0:
                raise ValueError("condensing: continuity rows must be z_{k+1} - F(z_k, ...) (gap closing)")
            Hcc, Fc = H[ic, ic], A[rk, ic]
            Hk, qk, Ad, ck, E, e, Lv, Uv, piv = condense(
                A[rc, ic], A[rc, iy], g[rc], Fc, A[rk, iy], g[rk], H[iy, iy], H[iy, ic], Hcc, grad[iy], grad[ic])
            pivots.append(piv)
            r0 = rpos[rk[0]]
            Ac[r0:r0 + nx, _ints(vpos[iy])] = Ad
            Ac[r0:r0 + nx, _ints(vpos[inext])] = Fn
            cd[r0:r0 + nx] = ck
            Hc_blocks.append(Hk)
            qc.append(qk)
            # recovery: dzc = E dy + e; mu = -G_c^{-T} (H_cy dy + H_cc dzc + grad_c + F_c^T lambda)
            self._rec.append([aux.add(x) for x in (E, e, Lv, Uv, H[ic, iy], Hcc, Fc, grad[ic])])
            self._stages.append({"H": Hk, "q": qk, "Ad": Ad, "c": ck})
        iK = _ints(iZ[K])
        Hc_blocks.append(H[iK, iK])
        qc.append(grad[iK])
        self._HK, self._qK = H[iK, iK], grad[iK]
        for i in self.general_rows:
            r = int(self.row_full[i])
            cols = _ints(y_idx[gstage[r]])
            Ac[int(i), _ints(vpos[cols])] = A[r, cols]
        self._general_jac = {int(self.row_full[i]): A[int(self.row_full[i]), :] for i in self.general_rows}
        self.Hc, self.qc, self.Ac, self.cd = ca.diagcat(*Hc_blocks), ca.vertcat(*qc), Ac, cd
        self.aux = aux.vector()
        self.pivot_min = ca.mmin(ca.fabs(ca.vertcat(*pivots))) if pivots else ca.SX(np.inf)
        """The smallest |pivot| of the collocation matrices' LU (:data:`PIVOT_MIN`)."""
        self._w, self._p, self._lam, self._g = w, p, lam, g

        # ---- what the feedback needs: the general rows' residual (they may hold x0) ----
        self.general = ca.Function("rti_general_rows", [w, p], [g[_ints(self.row_full[self.general_rows])]])

    # ------------------------------------------------------------------ HPIPM
    def hpipm_functions(self) -> tuple[ca.Function, ca.Function]:
        """(prepare, recover).

        prepare(w, p, lam) -> (Hc, qc, Ac, bc, aux, pivot_min): the condensed QP's Hessian,
        gradient, Jacobian, the right-hand side -c of its continuity rows (0 at the general
        rows: their residual comes at the feedback), the recovery data and the smallest pivot.
        recover(aux, dv, lam_a, lam_x) -> (dw, lam_g, lam_x) of the full QP.
        """
        prep = ca.Function("rti_prepare_condensed", [self._w, self._p, self._lam],
                           [self.Hc, ca.densify(self.qc), self.Ac, ca.densify(-self.cd), ca.densify(self.aux),
                            self.pivot_min],
                           ["w", "p", "lam"], ["h", "g", "a", "b", "aux", "pivot_min"])
        aux = ca.SX.sym("aux", self.aux.numel())
        dv = ca.SX.sym("dv", self.nv)
        lam_a = ca.SX.sym("lam_a", self.nrc)
        lam_xv = ca.SX.sym("lam_x", self.nv)
        dw, lam_g = self._recover(aux, dv, lam_a)
        lam_x = ca.SX(self.nw, 1)
        lam_x[_ints(self.v_full)] = lam_xv
        rec = ca.Function("rti_recover", [aux, dv, lam_a, lam_xv], [ca.densify(x) for x in (dw, lam_g, lam_x)],
                          ["aux", "dv", "lam_a", "lam_xv"], ["dw", "lam_g", "lam_x"])
        return prep, rec

    def _recover(self, aux: ca.SX, dv: ca.SX, lam_a: ca.SX) -> tuple[ca.SX, ca.SX]:
        """Full step and constraint multipliers from the condensed ones (the module docstring)."""
        nx, nu, nc = self.nx, self.nu, self.nc
        ny = nx + nu
        dw = ca.SX(self.nw, 1)
        dw[_ints(self.v_full)] = dv
        lam_g = ca.SX(self.ng, 1)
        lam_g[_ints(self.row_full)] = lam_a
        for k in range(self.K):
            blocks = [_Pack.rebuild(tok, aux) for tok in self._rec[k]]
            dy = dv[k * ny:(k + 1) * ny]
            lk = lam_a[_ints(self._dyn_pos(k))]
            dc, mu = self._recover_interval(*blocks, dy, lk)
            dw[_ints(self.zc_full[k * nc:(k + 1) * nc])] = dc
            lam_g[_ints(self._coll_rows(k))] = mu
        return dw, lam_g

    def _dyn_pos(self, k: int) -> np.ndarray:
        return self.dynamic_rows[k * self.nx:(k + 1) * self.nx]

    def _coll_rows(self, k: int) -> np.ndarray:
        return self._coll[k]

    # ------------------------------------------------------------------ Riccati
    def riccati_available(self) -> bool:
        """True if the only general rows are nx initial-state rows with the identity on z_0."""
        gen = [int(r) for r in self.row_full[self.general_rows]]
        if len(gen) != self.nx or self.structure["ng"][0] != self.nx:
            return False
        J = ca.vertcat(*[self._general_jac[r] for r in gen])
        iz0 = _ints(self.v_full[:self.nx])
        if not J.is_constant():
            return False
        Jd = np.array(ca.DM(J))
        rest = np.delete(Jd, iz0, axis=1)
        return bool(np.array_equal(Jd[:, iz0], np.eye(self.nx)) and not rest.any())

    def riccati_functions(self) -> tuple[ca.Function, ca.Function]:
        """(prepare, feedback) of the condensed QP without bounds, solved by the Riccati recursion.

        prepare(w, p, lam) -> (data, aux, pivot_min): the backward pass (gains, cost-to-go,
        dynamics) and the recovery data; feedback(data, aux, g0) -> (dw, lam_g, lam_x), ``g0``
        the initial-state rows' residual (dz_0 = -g0).
        """
        if not self.riccati_available():
            raise ValueError("Riccati: the QP has constraint rows other than the initial state")
        nx, K = self.nx, self.K
        backward, forward = _riccati_functions(nx, self.nu)
        pack = _Pack()
        P, pv = self._HK, self._qK
        toks = [None] * K
        for k in reversed(range(K)):
            st = self._stages[k]
            Kk, kk, Am, Bm, b, Pk, pk = backward(P, pv, st["H"], st["q"], st["Ad"], st["c"])
            toks[k] = [pack.add(x) for x in (Kk, kk, Am, Bm, b, P, pv)]
            P, pv = Pk, pk
        t0 = [pack.add(P), pack.add(pv)]
        data = pack.vector()
        prep = ca.Function("rti_prepare_riccati", [self._w, self._p, self._lam],
                           [ca.densify(data), ca.densify(self.aux), self.pivot_min],
                           ["w", "p", "lam"], ["data", "aux", "pivot_min"])

        # the forward pass, on the data as symbols
        d = ca.SX.sym("data", data.numel())
        aux = ca.SX.sym("aux", self.aux.numel())
        g0 = ca.SX.sym("g0", nx)
        z = -g0
        P0, p0 = (_Pack.rebuild(t, d) for t in t0)
        dv, lam_a = [], [None] * self.nrc
        for k in range(K):
            u, zn, lk = forward(*[_Pack.rebuild(t, d) for t in toks[k]], z)
            for i, pos in enumerate(self._dyn_pos(k)):
                lam_a[int(pos)] = lk[i]
            dv += [z, u]
            z = zn
        dv.append(z)
        lam0 = -(ca.mtimes(P0, -g0) + p0)
        for i, pos in enumerate(self.general_rows):
            lam_a[int(pos)] = lam0[i]
        dw, lam_g = self._recover(aux, ca.vertcat(*dv), ca.vertcat(*lam_a))
        fb = ca.Function("rti_feedback_riccati", [d, aux, g0],
                         [ca.densify(x) for x in (dw, lam_g, ca.SX(self.nw, 1))],
                         ["data", "aux", "g0"], ["dw", "lam_g", "lam_x"])
        return prep, fb
