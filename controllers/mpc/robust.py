"""Robust multi-stage (scenario-tree) MPC over a grid of tissue models.

The idea of do-mpc's robust multi-stage MPC (written here from the problem statement, no code
taken): the tissue's (alpha, beta) is uncertain, so every re-plan solves one NLP over S
scenarios, s = 1..S, each a copy of MPC's collocation problem (Sec. IV-C, Eq. 12; the
transcription of :mod:`graspsim.controllers.optimal.transcription`) on its own model
(alpha_s, beta_s) = (a_s alpha, b_s beta) of the belief's, with its own trajectory, feedforward
(Eq. 1) and u_r (Eq. 5) along the task's reference::

    min  sum_s w_s J_s(x_s, u_s)        (w_s = 1/S; J_s the horizon's J of Eq. 4 under model s)
    s.t. each scenario's collocation constraints from the same x0 (the EKF's estimate),
         u_s = u_1 on the applied part of the horizon (non-anticipativity)

The applied part is the plan's intervals within t_a (at least the first): the force the loop
will apply before the next re-plan is one force, whatever the tissue; after it, each scenario
may react (recourse). With t_a = t_p (the paper's MPC) the whole plan is shared: one plan
minimising the scenarios' mean cost. The force is u_s = u_ff,s + delta_s, so the shared force is
``delta_s - delta_1 = u_ff,1 - u_ff,s`` (parameters of the NLP): per collocation point with
``control="collocation"``, as the interval's B-weighted mean with ``control="hold"`` (one held
correction per interval cannot make two feedforwards equal at every point).

Scenario 1 is the grid's point nearest the belief (log distance): the applied force is its
u_ff + delta. With every scenario equal to the belief, the NLP is S copies of ``mpc``'s and its
optimum is ``mpc``'s plan (tests/test_mpc_adaptive.py checks this to the solver's tolerance).

The grid (``scenario_scale`` (lo, hi), ``scenario_points`` n per axis): n log-spaced factors
from lo to hi on alpha and on beta, n x n scenarios (default 3 x 3, factors 0.5, 1, 2: the
expected error of a model within a factor 2); ``scenarios`` gives the (alpha, beta) factors
explicitly instead. 1..50 scenarios.

Solver (``tree_solver``). The stacked NLP (S x 902 variables at t_p = 1 s, h = 10 ms) is laid
out stage by stage (:class:`ScenarioTree`). A warm re-plan (``"sqp"``, the default) takes Newton
SQP steps on it, each QP condensed per scenario and solved by a Riccati recursion over the tree
(:mod:`graspsim.controllers.mpc.tree_sqp`), until the largest step is <= 1e-5 (scaled; quadratic
convergence leaves the point within ~1e-12 of the optimum); if they do not converge, IPOPT
(MUMPS) solves that re-plan from the same start. The first plan, cold, and ``"ipopt"`` are
IPOPT's. A warm start is the previous solution shifted, as ``mpc``'s; with t_a >= t_p nothing of
it is left in the new horizon and the start is every scenario's feedforward. At S = 9 a warm
solve takes ~4 Newton steps, ~12 ms, against ~120 ms for IPOPT (``graspsim bench``); the two
give the same plans (``tests/test_tree_sqp.py``).

The scenarios the task rules out (``task_feasible``, on by default on the fixed grid). The task's
reference is the truth's: the hold depth where the truth's force is half the peak force. Scenario s
tracks it only with Eq. 5's force at that depth, and on soft tissue the grid's stiff scenarios need
far more than the actuator can give: at 0.57x the belief's alpha and beta 18..1700 N, at 0.33x
90 N..2e5 N, against the 50-N limit. In the mean cost such a scenario dominates (its rho (u - u_r)^2
with u shared), the shared force is pulled towards its u_r, and the stacked NLP is scaled by it
(stiffness up to 7e6 N/m, omega ~1800 rad/s against h = 10 ms): the Newton SQP gives up, IPOPT
stalls for its 100 iterations (Inf in the stiff scenario's dynamics along the way), and the re-plan
falls back to the nominal plan, ~10 s a re-plan. Seed 0 at 5 %/5 %, (0.57, 0.57): with the whole
grid 7 of 19 warm re-plans fell back and J = 2.07 in 73 s; with only the two of the nine that the
50-N limit allows, every warm re-plan is a converged SQP and J = 0.29 in 3.5 s, the
tree's build included (the nominal ``mpc`` diverges there). A scenario whose hold force is above
the limit is not a tissue this task can be set on, and a tree with the input limit on it would be
infeasible; the grid keeps those at or below it (:func:`task_feasible_scenarios`; if none, the
softest alone).

The tree re-centred on what is learned (``adapt``, registered as ``mpc-robust-adaptive``; the idea
of multi-stage MPC with online parameter estimation, dual/adaptive multi-stage NMPC). A grid fixed
about the belief also hedges against tissues the measurements have already ruled out. With ``adapt``
the plan's x0 and the scenarios come from the joint EKF (:mod:`graspsim.controllers.estimation.joint_estimate`): at
every re-plan scenario s is (alpha_hat, beta_hat) exp(o_s), o_s = V diag(h) c_s, with
Sigma = V Lambda V^T the estimate's covariance of (ln alpha, ln beta), c_s the grid's log factors
over its largest L (in [-1, 1]^2; c = 0 is the estimate itself, scenario 1) and
h_i = min(k sqrt(lambda_i), L), k = ``scenario_sigmas`` (2). So the grid lies on the principal axes
of the uncertainty, at +-2 sigma on each: wide along the combination of alpha and beta the hold
cannot tell apart, narrow along the force at the held depth, which is well known; never wider than
the fixed grid (the prior, 0.7 in ln, gives the fixed grid at the first plan). The stacked NLP is
the same structure bound to the new values (:meth:`CollocationProblem.bind`, no rebuild); the
windows and the applied feedforward come from the run's kinematic tables
(:mod:`graspsim.controllers.mpc.model_windows`). Same cell: J = 3.4e-3 at t_a = 0.1 s. With scenarios all at
factor 1 the tree is ``mpc-adaptive``'s NLP S times (``tests/test_mpc_robust_adaptive.py``).
"""

from __future__ import annotations

import math
import time as _time
from dataclasses import replace
from typing import Any

import casadi as ca
import numpy as np

from graspsim.controllers.core.base import register
from graspsim.controllers.estimation.identification import (
    JointEKFSettings,
    ident_covariance,
    ident_parameters,
    joint_ekf_params,
)
from graspsim.controllers.estimation.joint_estimate import JointEKFEstimate
from graspsim.controllers.estimation.registry import require_estimator
from graspsim.controllers.estimation.state_ekf import EKFSettings
from graspsim.controllers.feedback.feedforward import feedforward_force, sample_times
from graspsim.controllers.mpc.model_windows import KinematicTables
from graspsim.controllers.mpc.nominal import MPC, _variant
from graspsim.controllers.mpc.tree_sqp import TreeSQP
from graspsim.controllers.optimal.transcription import TranscriptionOptions, _nlpsol, _status, problem
from graspsim.errors import ConfigError, SolverError, require_choice, require_positive
from graspsim.tissues.exponential import steady_input

MAX_SCENARIOS = 50
TREE_SOLVERS = ("sqp", "ipopt")
_TREES: dict = {}
"""Built scenario trees by (models, weights, K, options, shared intervals), the :data:`_TREES_MAX` latest."""
_TREES_MAX = 2
"""A run builds two trees (warm and cold options) of S problems each; a sweep's cells have a tree
each (rho of Eq. 25 follows the truth), so only the current cell's are worth keeping."""


def task_feasible_scenarios(grid, belief, hold_position: float, limit: float) -> tuple[list, list]:
    """The grid's scenarios on which the task can be done within the actuator limit, and the others.

    Scenario s can hold the reference only with Eq. 5's force alpha_s (exp(beta_s p_hold) - 1) at
    the reference's hold depth p_hold; above ``limit`` (the actuator's, the peak force) no admissible
    force tracks the task there, so s is not a tissue the task can be set on. Kept: those within
    ``limit`` (relative tolerance 1e-9, so that a scenario exactly at the limit, e.g. 2 alpha on the
    belief's own hold at half the peak force, is kept whatever the rounding), in the grid's order,
    the one nearest (1, 1) in log distance first. None within: the one of the smallest hold force
    alone (``mpc`` on that model), every other dropped.
    """
    force = [float(steady_input(hold_position, a * belief.alpha, f * belief.beta)) for a, f in grid]
    keep = [g for g, u in zip(grid, force) if u <= limit * (1.0 + 1e-9)]
    if not keep:
        keep = [grid[int(np.argmin(force))]]
    keep = nominal_first(keep)
    return keep, [g for g in grid if g not in keep]


def nominal_first(pairs: list) -> list:
    """``pairs`` of (alpha factor, beta factor) with the one nearest (1, 1) in log distance first,
    the others in their order (the tree's first scenario is its nominal one)."""
    i0 = min(range(len(pairs)), key=lambda i: math.log(pairs[i][0]) ** 2 + math.log(pairs[i][1]) ** 2)
    return [pairs[i0]] + pairs[:i0] + pairs[i0 + 1:]


def scenario_grid(scale=(0.5, 2.0), points: int = 3, scenarios=None) -> list[tuple[float, float]]:
    """The (alpha factor, beta factor) of every scenario, the one nearest (1, 1) first.

    Raises:
        ConfigError: not 1..50 scenarios, a factor not finite and > 0, lo > hi.
    """
    if scenarios is not None:
        try:
            pairs = [(float(a), float(b)) for a, b in scenarios]
        except (TypeError, ValueError):
            raise ConfigError("scenarios", scenarios, "allowed: a list of (alpha factor, beta factor) pairs") from None
    else:
        if not isinstance(points, (int, np.integer)) or isinstance(points, bool) or points < 1:
            raise ConfigError("scenario_points", points, f"allowed: an integer 1..{math.isqrt(MAX_SCENARIOS)}")
        try:
            lo, hi = (float(v) for v in scale)
        except (TypeError, ValueError):
            raise ConfigError("scenario_scale", scale,
                              "allowed: (lo, hi), factors of the belief's alpha and beta") from None
        if not (lo > 0 and hi >= lo and math.isfinite(hi)):
            raise ConfigError("scenario_scale", scale, "allowed: 0 < lo <= hi, finite")
        f = np.exp(np.linspace(math.log(lo), math.log(hi), int(points))) if points > 1 else np.array([1.0])
        pairs = [(float(a), float(b)) for a in f for b in f]
    n = len(pairs)
    if not 1 <= n <= MAX_SCENARIOS:
        raise ConfigError("scenarios", n, f"allowed: 1..{MAX_SCENARIOS} scenarios")
    for a, b in pairs:
        if not (math.isfinite(a) and math.isfinite(b) and a > 0 and b > 0):
            raise ConfigError("scenarios", (a, b), "allowed: finite factors > 0")
    return nominal_first(pairs)


class ScenarioWindows(tuple):
    """Every scenario's :class:`~graspsim.controllers.optimal.transcription.ReferenceWindow` over one
    horizon (scenario 1 first)."""


class _TreeTable:
    """Every scenario's reference table of a run; ``window(j, n)`` the :class:`ScenarioWindows` of intervals j.."""

    def __init__(self, tables) -> None:
        self.tables = list(tables)

    def window(self, j: int, n_intervals: int) -> ScenarioWindows:
        return ScenarioWindows(t.window(j, n_intervals) for t in self.tables)


class ScenarioTree:
    """The stacked NLP of S collocation problems with the shared first controls.

    Laid out stage by stage, as one multi-stage problem whose state is every scenario's state:
    stage k holds (z_k^1..z_k^S; u_k^1..u_k^S; zc_k^1..zc_k^S) and the rows (continuity^1..S;
    collocation^1..S; the initial state^1..S at k = 0; non-anticipativity u_k^s - u_k^1 = c_k^s,
    s = 2..S, at the shared stages k < n_shared), x0 one parameter of all scenarios. So the tree
    has the layout of a multi-stage problem (``_iZ``, ``_iU``, ``_iZC``, ``_igk``, ``_igc``,
    ``initial_state_parameters``; :meth:`arguments`, :meth:`solution` as a
    :class:`~graspsim.controllers.optimal.transcription.CollocationProblem`'s) with S nx states and S nu controls
    per stage: the KKT matrix stays banded for IPOPT, and :attr:`perm_w`, :attr:`perm_g` give each
    scenario's variables and rows in it.

    ``solve`` as :meth:`CollocationProblem.solve` (same arguments, returns scenario 1's solution,
    ``raw`` the whole tree's point). ``method``: ``"sqp"`` (default) takes Newton SQP steps
    (:class:`~graspsim.controllers.mpc.tree_sqp.TreeSQP`) from a warm start and falls back to IPOPT on the
    stacked NLP if they do not converge; ``"ipopt"``: IPOPT (MUMPS) only. A cold solve (no start)
    and a bounded input (``input_limit``) are IPOPT's.
    """

    def __init__(self, problems, references, n_shared: int, options: TranscriptionOptions) -> None:
        self.problems, self.references = list(problems), list(references)
        self.fallback = True
        """On a tree that does not converge, plan on the nominal scenario alone (:meth:`_nominal`)
        instead of raising :class:`SolverError`; set per run from ``RobustMPC.tree_fallback``."""
        self.method = "sqp"
        pr0 = self.problems[0]
        self.S = S = len(self.problems)
        self.K, self.d = K, d = pr0.K, pr0.d
        self.nx1, self.nu1 = nx, nu = pr0.nx, pr0.nu
        self.nc1 = nc = nx * d
        self.nw1, self.ng1 = pr0.nw, pr0.ng
        self.n_internal = pr0.n_internal
        self.n_shared = ns = min(int(n_shared), K)
        self.weights = np.full(S, 1.0 / S)
        self.nw = S * pr0.nw

        # ---- variables, stage by stage: every scenario's z_k, then u_k, then zc_k ----
        per = S * (nx + nu + nc)
        self.perm_w = pw = np.empty((S, pr0.nw), int)
        """perm_w[s, i]: where variable i of scenario s's problem sits in the tree's w."""
        self._iZ = np.empty((K + 1, S * nx), int)
        self._iU = np.empty((K, S * nu), int)
        self._iZC = np.empty((K, S * nc), int)
        kk, kz = np.arange(K)[:, None], np.arange(K + 1)[:, None]
        for s in range(S):
            z = per * kz + s * nx + np.arange(nx)
            u = per * kk + S * nx + s * nu + np.arange(nu)
            c = per * kk + S * (nx + nu) + s * nc + np.arange(nc)
            pw[s][pr0._iZ], pw[s][pr0._iU], pw[s][pr0._iZC] = z, u, c
            self._iZ[:, s * nx:(s + 1) * nx], self._iU[:, s * nu:(s + 1) * nu] = z, u
            self._iZC[:, s * nc:(s + 1) * nc] = c

        # ---- rows, stage by stage ----
        n_end = pr0.ng - (K * (nx + nc) + nx)  # a fixed end's rows (Eq. 18), per scenario
        sizes = [S * (nx + nc) + (S * nx if k == 0 else 0) + ((S - 1) * nu if k < ns else 0) for k in range(K)]
        off = np.concatenate([[0], np.cumsum(sizes)]).astype(int)
        self.ng = int(off[-1] + S * n_end)
        self.perm_g = pg = np.empty((S, pr0.ng), int)
        self._igk = np.empty((K, S * nx), int)
        self._igc = np.empty((K, S * nc), int)
        self._ina = np.empty((ns, S - 1, nu), int)  # the non-anticipativity rows
        for s in range(S):
            cont = off[:-1, None] + s * nx + np.arange(nx)
            coll = off[:-1, None] + S * nx + s * nc + np.arange(nc)
            pg[s][pr0._igk], pg[s][pr0._igc] = cont, coll
            pg[s][pr0._ig0] = S * (nx + nc) + s * nx + np.arange(nx)
            pg[s][pr0.ng - n_end:] = off[-1] + s * n_end + np.arange(n_end)
            self._igk[:, s * nx:(s + 1) * nx], self._igc[:, s * nc:(s + 1) * nc] = cont, coll
        for k in range(ns):
            first = off[k] + S * (nx + nc) + (S * nx if k == 0 else 0)
            self._ina[k] = first + np.arange((S - 1) * nu).reshape(S - 1, nu)
        assert np.unique(np.concatenate([pg.ravel(), self._ina.ravel()])).size == self.ng

        # ---- the NLP: each scenario's on its slice of w, x0 shared ----
        self.np1 = np1 = int(pr0.nlp["p"].numel())
        sl = pr0.initial_state_parameters
        if (sl.start, sl.stop) != (0, nx):
            raise ValueError("ScenarioTree: x0 must lead each problem's parameters")
        W = ca.SX.sym("w", self.nw)
        X0 = ca.SX.sym("x0", nx)
        P = [ca.SX.sym(f"p{s}", np1 - nx) for s in range(S)]
        C = ca.SX.sym("na", (S - 1) * ns * nu)
        funcs: dict = {}
        f, rows = 0, [None] * self.ng
        for s, pr in enumerate(self.problems):
            F = funcs.get(id(pr.nlp))
            if F is None:
                F = funcs[id(pr.nlp)] = ca.Function("scenario", [pr.nlp["x"], pr.nlp["p"]], [pr.nlp["f"], pr.nlp["g"]])
            fs, gs = F(W[pw[s].tolist()], ca.vertcat(X0, P[s]))
            f += self.weights[s] * fs
            for i, e in zip(pg[s], ca.vertsplit(gs)):
                rows[i] = e
        iu = pr0._iU[:ns]  # (ns, nu): the shared control values in a scenario's w
        for s in range(1, S):
            for k in range(ns):
                for j in range(nu):
                    rows[self._ina[k, s - 1, j]] = (W[pw[s][iu[k, j]]] - W[pw[0][iu[k, j]]]
                                                    - C[((s - 1) * ns + k) * nu + j])
        self.nlp = {"x": W, "p": ca.vertcat(X0, *P, C), "f": f, "g": ca.vertcat(*rows)}
        self.initial_state_parameters = slice(0, nx)
        # the tree's NLP stays in CasADi's virtual machine whatever ``codegen`` says: its C would be about
        # the scenarios' number times the nominal problem's ~3 MB (~20-30 s to compile); not tried
        self.solver = _nlpsol(self.nlp, replace(options, solver="ipopt", codegen="off"), K, d, nu, self.ng)
        self.options = options
        self._sqp = None

    # ------------------------------------------------------------------ layout helpers
    def _part(self, start: dict | None, s: int) -> dict | None:
        """Scenario s's part of a tree point (``x``, ``lam_g``, ``lam_x``)."""
        if start is None:
            return None
        out = {"x": start["x"][self.perm_w[s]]}
        if "lam_g" in start:
            out["lam_g"] = start["lam_g"][self.perm_g[s]]
        if "lam_x" in start:
            out["lam_x"] = start["lam_x"][self.perm_w[s]]
        return out

    def reference_table(self, reference, n_mesh: int, offset: float = 0.0) -> _TreeTable:
        """Every scenario's reference table (:meth:`CollocationProblem.reference_table`) over its own
        reference (u_r, u_ff of its model); ``reference``, the belief's, is not used."""
        return _TreeTable(pr.reference_table(rf, n_mesh, offset) for pr, rf in zip(self.problems, self.references))

    def reference_samples(self, reference, t0: float) -> ScenarioWindows:
        return ScenarioWindows(pr.reference_samples(rf, t0) for pr, rf in zip(self.problems, self.references))

    def shift(self, raw: dict, n: int) -> dict:
        """Every scenario's primal/dual start shifted by ``n`` intervals (:meth:`CollocationProblem.shift`);
        the non-anticipativity multipliers too (the last shared stage's repeated). ``n >= K``: the
        feedforward point with zero multipliers."""
        if n >= self.K and self.options.feedforward:
            # nothing of the last plan is left in the new horizon (t_a >= t_p): start at the
            # feedforward of every scenario (e = 0, delta = 0, feasible) rather than at the last
            # interval repeated K times
            return {key: np.zeros_like(raw[key]) for key in raw}
        out = {key: raw[key].copy() for key in raw}
        for s, pr in enumerate(self.problems):
            sh = pr.shift(self._part(raw, s), n)
            out["x"][self.perm_w[s]] = sh["x"]
            if "lam_x" in sh:
                out["lam_x"][self.perm_w[s]] = sh["lam_x"]
            if "lam_g" in sh:
                out["lam_g"][self.perm_g[s]] = sh["lam_g"]
        if "lam_g" in raw and self.n_shared and self.S > 1:
            lam = raw["lam_g"][self._ina]
            out["lam_g"][self._ina] = lam[np.minimum(np.arange(self.n_shared) + n, self.n_shared - 1)]
        return out

    def arguments(self, x0, ref, *, x_final=(0.0, 0.0), terminal_weights=(0.0, 0.0),
                  input_limit: float | None = None, start: dict | None = None) -> dict:
        """The stacked NLP's inputs (p, lbx, ubx, lbg, ubg, x0, lam_x0, lam_g0) from every scenario's
        (:meth:`CollocationProblem.arguments` on its window of ``ref``, a :class:`ScenarioWindows`)."""
        S, nx, ns = self.S, self.nx1, self.n_shared
        parts = [pr.arguments(x0, w, x_final=x_final, terminal_weights=terminal_weights, input_limit=input_limit,
                              start=self._part(start, s)) for s, (pr, w) in enumerate(zip(self.problems, ref))]
        offs = []
        for s in range(1, S):  # the shared force: delta_s - delta_1 = u_ff,1 - u_ff,s
            du = ((ref[0].points[:ns, :, 3] - ref[s].points[:ns, :, 3]) if self.options.feedforward
                  else np.zeros((ns, self.d)))
            offs.append(du if self.nu1 == self.d else du @ self.problems[0].B[1:, None])
        p = np.concatenate([parts[0]["p"][:nx]] + [a["p"][nx:] for a in parts] + [o.ravel() for o in offs])
        out = {"p": p, "lbg": 0.0, "ubg": 0.0}
        for key, n, perm in (("x0", self.nw1, self.perm_w), ("lbx", self.nw1, self.perm_w),
                             ("ubx", self.nw1, self.perm_w), ("lam_x0", self.nw1, self.perm_w),
                             ("lam_g0", self.ng1, self.perm_g)):
            v = np.zeros(self.nw if perm is self.perm_w else self.ng)
            for s, a in enumerate(parts):
                v[perm[s]] = np.broadcast_to(np.asarray(a[key], float), (n,))
            out[key] = v
        if start is not None and "lam_g" in start and S > 1:
            out["lam_g0"][self._ina] = start["lam_g"][self._ina]
        return out

    def solution(self, x, lam_g, lam_x, f: float, ref, t0: float, stats: dict):
        """Scenario 1's :class:`CollocationSolution` (its plan is the applied one); ``raw`` the tree's point."""
        x, lam_g, lam_x = (np.asarray(v, float).ravel() for v in (x, lam_g, lam_x))
        p0 = self.perm_w[0]
        sol = self.problems[0].solution(x[p0], lam_g[self.perm_g[0]], lam_x[p0], f, ref[0], t0, stats)
        sol.raw = {"x": x, "lam_g": lam_g, "lam_x": lam_x}
        return sol

    # ------------------------------------------------------------------ solve
    def _nominal(self, x0, ref, t0, x_final, terminal_weights, input_limit, tree_stats):
        """Scenario 1's problem alone (``mpc``'s plan on the nominal model), cold: the re-plan of a
        tree that did not converge. Its ``raw`` is None, so the next re-plan starts the tree cold."""
        sol = self.problems[0].solve(x0, ref, t0=t0, x_final=x_final, terminal_weights=terminal_weights,
                                     input_limit=input_limit)
        sol.stats = dict(sol.stats, fallback=True, tree_status=tree_stats["status"],
                         tree_iterations=tree_stats["iterations"],
                         wall_time=tree_stats["wall_time"] + sol.stats["wall_time"])
        sol.raw = None
        return sol

    def sqp(self) -> TreeSQP:
        """The tree's :class:`~graspsim.controllers.mpc.tree_sqp.TreeSQP` (Newton steps, tree Riccati),
        built on first use."""
        if self._sqp is None:
            self._sqp = TreeSQP(self)
        return self._sqp

    def solve(self, x0, ref, *, t0=0.0, x_final=(0.0, 0.0), terminal_weights=(0.0, 0.0),
              input_limit=None, start=None):
        """Solve the tree from x0 at t0 over ``ref`` (a :class:`ScenarioWindows`; a single window
        is the belief's, and each scenario samples its own reference at t0 instead)."""
        if not isinstance(ref, ScenarioWindows):
            ref = self.reference_samples(None, t0)
        kw = {"x_final": x_final, "terminal_weights": terminal_weights, "input_limit": input_limit}
        w0 = _time.perf_counter()
        args = self.arguments(x0, ref, start=start, **kw)
        sqp_tried = start is not None and self.method == "sqp" and "lam_g" in start and input_limit is None
        if sqp_tried:
            sol = self.sqp().solve(args, ref, t0)
            if sol is not None:
                sol.stats["wall_time"] = _time.perf_counter() - w0  # the whole re-plan, arguments included
                return sol
        res = self.solver(**args)
        wall = _time.perf_counter() - w0
        st = self.solver.stats()
        stats = {"status": _status("ipopt", st), "success": bool(st["success"]),
                 "iterations": int(st["iter_count"]), "wall_time": wall, "scenarios": self.S, "method": "ipopt"}
        if sqp_tried:
            stats["sqp_failed"] = True
        if not st["success"]:
            if not self.fallback:
                raise SolverError("ipopt", stats["status"], f"after {stats['iterations']} iterations (scenario tree)")
            return self._nominal(x0, ref[0], t0, x_final, terminal_weights, input_limit, stats)
        x, lg, lx = (np.asarray(res[k], float).ravel() for k in ("x", "lam_g", "lam_x"))
        return self.solution(x, lg, lx, float(res["f"]), ref, t0, stats)


@register("mpc-robust")
class RobustMPC(JointEKFEstimate, MPC):
    """Multi-stage MPC over a grid of tissue models: the applied force shared, each scenario its own future.

    Args:
        scenario_scale: (lo, hi), the range of the factors on the belief's alpha and beta.
        scenario_points: factors per axis (log-spaced; n x n scenarios; odd n includes the belief).
        scenarios: explicit ((alpha factor, beta factor), ...) instead of the grid; 1..50.
        tree_fallback: a re-plan whose tree IPOPT does not solve is planned on the nominal
            scenario alone (``mpc``'s problem, counted in ``info()["tree_fallbacks"]``) instead of
            ending the run with a SolverError. With noisy state estimates the stacked NLP can stall
            (IPOPT: Search_Direction_Becomes_Too_Small) short of tol = 1e-10.
        max_iter: IPOPT's iteration limit on the tree (100, not ``mpc``'s 500: a tree that has not
            converged in 100 iterations has stalled, measured on soft tissue at 5 %/5 %, and 400 more
            cost a minute before the nominal fallback).
        tree_solver: ``"sqp"`` (default): a warm re-plan takes Newton SQP steps (exact Hessian, each
            QP solved by the tree Riccati recursion of :mod:`graspsim.controllers.mpc.tree_sqp`) until the largest
            step is <= 1e-5 (scaled), IPOPT if they do not converge; ``"ipopt"``: IPOPT on the stacked
            NLP at every re-plan (:class:`ScenarioTree`).
        estimator: ``mpc``'s (``"ekf"``, ``"measurement"``) or ``"joint_ekf"``: the plan's x0 from the
            joint EKF of :mod:`graspsim.controllers.estimation.joint_estimate` (its alpha, beta are learned but the tree
            stays on the grid about the belief unless ``adapt``), settings ``joint_ekf``.
        adapt: re-centre the tree at every re-plan on the joint EKF's estimate (needs
            ``estimator="joint_ekf"``; the registered ``mpc-robust-adaptive``): the scenarios are
            (alpha_hat, beta_hat) times the grid's factors, spread as ``scenario_sigmas`` says.
        scenario_sigmas: with ``adapt``, the grid placed on the principal axes of the estimate's
            covariance of (ln alpha, ln beta) at +-``scenario_sigmas`` sigma on each, each no wider
            than the grid's own log span; None: the grid's factors as they are, about the estimate.
        task_feasible: on the fixed grid (not with ``adapt``), keep only the scenarios that can hold the
            task's reference within the actuator limit (:func:`task_feasible_scenarios`): a scenario
            whose Eq. 5 hold force at the reference's depth exceeds the peak force is one the task
            cannot have been set on, and in the tree it dominates the mean cost (its u_r is up to
            4000x the limit on the map's softest tissue) and stalls the solver. Dropped scenarios are
            in ``info()["scenarios_dropped"]``. False: the whole grid.

    Every other option is :class:`~graspsim.controllers.mpc.nominal.MPC`'s (solver: IPOPT on the stacked NLP).
    """

    def __init__(self, *, scenario_scale: tuple[float, float] = (0.5, 2.0), scenario_points: int = 3,
                 scenarios: tuple | None = None, prediction_horizon: float = 1.0, applied_horizon: float = 1.0,
                 control_interval: float = 0.01, control: str = "hold", feedforward: bool = True,
                 input_limit: float | None = None, terminal_weights: tuple[float, float] = (0.0, 0.0),
                 estimator: str = "ekf", ekf: EKFSettings = EKFSettings(),
                 joint_ekf: JointEKFSettings = JointEKFSettings(), warm_start: str = "primal_dual", degree: int = 3,
                 scheme: str = "radau", tol: float = 1e-10, max_iter: int = 100,
                 tree_fallback: bool = True, tree_solver: str = "sqp", adapt: bool = False,
                 scenario_sigmas: float | None = 2.0, task_feasible: bool = True) -> None:
        self._init_options = {k: v for k, v in locals().items() if k != "self"}  # for the twin
        self.grid = scenario_grid(scenario_scale, scenario_points, scenarios)  # bad input before any work
        if not isinstance(adapt, bool):
            raise ConfigError("adapt", adapt, "allowed: true or false")
        if not isinstance(task_feasible, bool):
            raise ConfigError("task_feasible", task_feasible, "allowed: true or false")
        self.task_feasible = task_feasible
        self._run_grid, self._dropped = list(self.grid), []
        if adapt and estimator != "joint_ekf":
            raise ConfigError("estimator", estimator,
                              "allowed: joint_ekf with adapt (the tree is re-centred on its estimate)")
        if scenario_sigmas is not None:
            require_positive("scenario_sigmas", scenario_sigmas)
        self.adapt = adapt
        self.scenario_sigmas = None if scenario_sigmas is None else float(scenario_sigmas)
        require_choice("tree_solver", tree_solver, TREE_SOLVERS)
        require_estimator("mpc-robust", estimator)
        if not isinstance(joint_ekf, JointEKFSettings):
            raise ConfigError("joint_ekf", joint_ekf, "allowed: a JointEKFSettings")
        if joint_ekf.relaxation_basis:
            raise ConfigError("joint_ekf.relaxation_basis", list(joint_ekf.relaxation_basis),
                              "allowed: () for mpc-robust (its scenarios are exponential laws; "
                              "mpc-adaptive learns a relaxation)")
        self.joint_ekf = joint_ekf
        self._estimator_params = np.zeros(0)
        self._initial = np.zeros(0)
        self.tree_solver = tree_solver
        if not isinstance(tree_fallback, bool):
            raise ConfigError("tree_fallback", tree_fallback, "allowed: true or false")
        self.tree_fallback = tree_fallback
        MPC.__init__(self, prediction_horizon=prediction_horizon, applied_horizon=applied_horizon,
                     control_interval=control_interval, control=control, feedforward=feedforward,
                     input_limit=input_limit, terminal_weights=terminal_weights,
                     estimator="ekf" if estimator == "joint_ekf" else estimator, ekf=ekf,
                     warm_start=warm_start, degree=degree, scheme=scheme, tol=tol, max_iter=max_iter,
                     solver="ipopt", mode="converged")
        self.estimator = estimator
        self.scenario_scale = tuple(float(v) for v in scenario_scale)
        self.scenario_points = scenario_points

    def known_model_twin(self) -> "RobustMPC | None":
        """With the joint EKF (``mpc-robust-adaptive``): the same tree controller, its tree fixed on
        the grid about the model (no re-centring) and its state from the joint EKF with learning
        off (the state EKF of the same settings, with the velocity where measured); with the state
        EKF or the measurement it learns nothing (None)."""
        if self.estimator != "joint_ekf":
            return None
        return RobustMPC(**{**self._init_options, "estimator": "ekf", "ekf": self.joint_ekf.state_filter(),
                            "adapt": False, "task_feasible": False})

    def check(self, scenario) -> None:
        super().check(scenario)
        if scenario.model_tissue is not None:
            raise ConfigError("model_tissue", scenario.belief_record.model,
                              "allowed: the exponential model for mpc-robust (its scenarios scale alpha, beta)")
        if self.estimator == "joint_ekf":
            joint_ekf_params(scenario, self.joint_ekf)  # refuses bad settings before any work

    def reset(self, scenario) -> None:
        super().reset(scenario)
        if self.estimator == "joint_ekf":
            self._joint_reset(scenario)
        b = scenario.belief
        self._run_grid, self._dropped = list(self.grid), []
        if self.task_feasible and not self.adapt:  # the fixed grid less the scenarios the task rules out
            self._run_grid, self._dropped = task_feasible_scenarios(
                self.grid, b, self._reference.hold_position, scenario.actuator_limit)
        models = [replace(b, alpha=a * b.alpha, beta=f * b.beta) for a, f in self._run_grid]
        refs = [replace(self._reference, model=m) for m in models]
        n_shared = max(1, self.n_applied_intervals)
        trees = {}
        for opts in {self.transcription, self._cold}:
            key = (tuple(models), scenario.task_weights, self.n_intervals, opts, n_shared)
            if key not in _TREES:  # built once per structure and grid, as the transcription's problems
                prs = [problem(m, scenario.task_weights, self.n_intervals, opts) for m in models]
                while len(_TREES) >= _TREES_MAX:
                    _TREES.pop(next(iter(_TREES)))
                _TREES[key] = ScenarioTree(prs, refs, n_shared, opts)
            trees[opts] = _TREES[key]
            trees[opts].references = refs  # the task's reference of this run, u_r and u_ff of each model
            trees[opts].fallback = self.tree_fallback
            trees[opts].method = self.tree_solver
        self._problem = trees[self.transcription]
        self._problem_cold = trees[self._cold]
        for tree in (self._problem, self._problem_cold):  # undo the last adaptive run's re-binding
            tree.problems = [problem(m, scenario.task_weights, self.n_intervals, tree.options) for m in models]
        self._ref_tables = {0: self._problem.reference_table(None, self._n_mesh)}  # every scenario's windows
        if self.tree_solver == "sqp":
            self._problem.sqp()  # built with the tree (once per grid and structure), not in the first re-plan
        t_mid = np.minimum(sample_times(self._n, self._dt), self._reference.spec.t_final)
        if self.transcription.feedforward:  # the applied force is scenario 1's u_ff + delta
            self._uff = feedforward_force(refs[0], t_mid)
        if self.adapt:
            self._belief = b
            self._models = models
            self._kin = KinematicTables(self._reference, self._problem.problems[0], self._n_mesh, t_mid)
            lg = np.log(np.array(self.grid, float))  # (S, 2): the grid's log factors
            self._log_span = float(np.max(np.abs(lg)))
            self._grid_unit = lg / self._log_span if self._log_span > 0 else lg  # in [-1, 1]^2

    # ------------------------------------------------------------------ the re-centred tree (adapt)
    def scenario_models(self, state: np.ndarray) -> list:
        """The scenarios' models about the joint EKF's ``state``: (alpha_hat, beta_hat) times
        exp(offset_s), offset_s = V diag(min(k sqrt(lambda_i), L)) c_s, with Sigma = V Lambda V^T the
        covariance of (ln alpha, ln beta), k = ``scenario_sigmas``, c_s the grid's log factors over
        L, the grid's largest (so the nominal scenario, c = 0, is the estimate itself)."""
        a, b, _ = ident_parameters(self._params, state)
        if self.scenario_sigmas is None:
            off = self._grid_unit * self._log_span
        else:
            C = np.zeros((3, 3))
            ident_covariance(self._params, state, C)
            cov = C[:2, :2] / np.outer((a, b), (a, b))  # the covariance of (ln alpha, ln beta)
            lam, V = np.linalg.eigh(0.5 * (cov + cov.T))
            half = np.minimum(self.scenario_sigmas * np.sqrt(np.clip(lam, 0.0, None)), self._log_span)
            off = (self._grid_unit * half) @ V.T
        return [replace(self._belief, alpha=float(a * np.exp(o[0])), beta=float(b * np.exp(o[1]))) for o in off]

    def _recentre(self, k: int, y) -> None:
        """Bind the tree (and the first plan's cold tree) to the scenarios about the estimate at sample k."""
        models = self.scenario_models(self._corrected(y))
        self._models = models
        trees = (self._problem,) if self._prev is not None else (self._problem, self._problem_cold)
        for tree in trees:
            tree.problems = [pr.bind(m) for pr, m in zip(tree.problems, models)]
            tree.references = [replace(self._reference, model=m) for m in models]
        k1 = min(k + self._n_applied, self._n)
        if self.transcription.feedforward:  # scenario 1's Eq. 1, the applied force's feedforward
            self._uff[k:k1] = self._kin.feedforward(k, k1, models[0])

    def _ref_window(self, k: int):
        if not self.adapt:
            return super()._ref_window(k)
        phase, j = k % self._per, k // self._per
        if phase:
            return self._problem.reference_samples(None, k * self._dt)
        return ScenarioWindows(self._kin.window(j, self.n_intervals, m) for m in self._models)

    def _plan(self, k: int, t: float, y) -> None:
        if self.adapt:
            self._recentre(k, y)  # before MPC's _plan picks the tree and the reference window
        super()._plan(k, t, y)
        if self.adapt:
            m = self._models[0]
            self.solves[-1]["model"] = {"alpha": m.alpha, "beta": m.beta, "damping": m.damping}
            self.solves[-1]["scenarios"] = [[s.alpha, s.beta] for s in self._models]

    def resolve(self, i: int, *, solver: str = "ipopt"):
        raise NotImplementedError("mpc-robust: no single-problem re-solve (the plan is a scenario tree's)")

    def _estimate(self, y) -> np.ndarray:
        return self._joint_estimate(y) if self.estimator == "joint_ekf" else super()._estimate(y)

    def act(self, k, t, y) -> float:
        if self.estimator != "joint_ekf":
            return super().act(k, t, y)
        if k == self._next:
            self._plan(k, t, y)
        return self._joint_act(k, y)

    def trace(self) -> dict[str, np.ndarray]:
        out = super().trace()
        return self._joint_trace(out) if self.estimator == "joint_ekf" else out

    def info(self) -> dict[str, Any]:
        out = super().info()
        out.update({"scenarios": [list(p) for p in self._run_grid], "scenario_scale": list(self.scenario_scale),
                    "task_feasible": self.task_feasible, "scenarios_dropped": [list(p) for p in self._dropped],
                    "scenario_points": self.scenario_points, "n_shared_intervals": max(1, self.n_applied_intervals),
                    "tree_fallback": self.tree_fallback, "tree_solver": self.tree_solver,
                    "sqp_solves": sum(1 for s in self.solves if s.get("method") == "sqp"),
                    "tree_fallbacks": sum(1 for s in self.solves if s.get("fallback")),
                    "adapt": self.adapt, "scenario_sigmas": self.scenario_sigmas})
        return self._joint_info(out) if self.estimator == "joint_ekf" else out


AdaptiveRobustMPC = _variant(
    "mpc-robust-adaptive", {"estimator": "joint_ekf", "adapt": True, "applied_horizon": 0.1},
    """Multi-stage MPC on a tree re-centred on the joint EKF's estimate at every re-plan.

    ``mpc-robust`` with ``estimator="joint_ekf"``, ``adapt=True``: the 3 x 3 scenarios sit on the
    principal axes of the covariance of (ln alpha_hat, ln beta_hat) at +-2 sigma (never wider than
    the 0.5..2 grid), so the tree narrows as the tissue is learned; re-planning every 0.1 s
    (10 of the 100 intervals shared, the rest each scenario's recourse).""",
    base=RobustMPC, module=__name__)
