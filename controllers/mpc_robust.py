"""Robust multi-stage (scenario-tree) MPC over a grid of tissue models (issue 10 Sec. 3).

The idea of do-mpc's robust multi-stage MPC (written here from the problem statement, no code
taken): the tissue's (alpha, beta) is uncertain, so every re-plan solves one NLP over S
scenarios, s = 1..S, each a copy of MPC's collocation problem (Sec. IV-C, Eq. 12; the
transcription of :mod:`graspsim.controllers.transcription`) on its own model
(alpha_s, beta_s) = (a_s alpha, b_s beta) of the belief's, with its own trajectory, feedforward
(Eq. 1) and u_r (Eq. 5) along the task's reference:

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

Solver: IPOPT (MUMPS) on the stacked NLP (S x 902 variables at t_p = 1 s, h = 10 ms), warm
started from the previous solution shifted, as ``mpc``.
"""

from __future__ import annotations

import math
import time as _time
from dataclasses import asdict, replace
from typing import Any

import casadi as ca
import numpy as np

from graspsim.controllers.base import register
from graspsim.controllers.estimators import EKFSettings
from graspsim.controllers.feedforward import feedforward_force, sample_times
from graspsim.controllers.mpc import MPC
from graspsim.controllers.transcription import TranscriptionOptions, _nlpsol, _status, problem
from graspsim.errors import ConfigError, SolverError

MAX_SCENARIOS = 50
_TREES: dict = {}
"""Built scenario trees by (models, weights, K, options, shared intervals), the :data:`_TREES_MAX` latest."""
_TREES_MAX = 2
"""A run builds two trees (warm and cold options) of S problems each; a sweep's cells have a tree
each (rho of Eq. 25 follows the truth), so only the current cell's are worth keeping."""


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
            raise ConfigError("scenario_scale", scale, "allowed: (lo, hi), factors of the belief's alpha and beta") from None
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
    i0 = min(range(n), key=lambda i: math.log(pairs[i][0]) ** 2 + math.log(pairs[i][1]) ** 2)
    return [pairs[i0]] + pairs[:i0] + pairs[i0 + 1:]


class ScenarioTree:
    """The stacked NLP of S collocation problems with the shared first controls; ``solve`` as
    :meth:`CollocationProblem.solve` (same arguments, returns scenario 1's solution)."""

    def __init__(self, problems, references, n_shared: int, options: TranscriptionOptions) -> None:
        self.problems, self.references = list(problems), list(references)
        self.fallback = True
        """On a tree that does not converge, plan on the nominal scenario alone (:meth:`_nominal`)
        instead of raising :class:`SolverError`; set per run from ``RobustMPC.tree_fallback``."""
        pr0 = self.problems[0]
        self.S = S = len(self.problems)
        self.K, self.d, self.nu, self.nw, self.ng = pr0.K, pr0.d, pr0.nu, pr0.nw, pr0.ng
        self.nx = getattr(pr0, "nx", 2)  # the model's state size (2: the exponential law)
        self.n_internal = getattr(pr0, "n_internal", 0)  # internal states of the model (none)
        self.n_shared = ns = min(int(n_shared), pr0.K)
        self.np_ = int(pr0.nlp["p"].numel())
        self.weights = np.full(S, 1.0 / S)
        iu = pr0._iU[:ns].ravel()  # the shared control values, in each scenario's w
        self._iu = iu
        X = [ca.SX.sym(f"w{s}", self.nw) for s in range(S)]
        P = [ca.SX.sym(f"p{s}", self.np_) for s in range(S)]
        C = ca.SX.sym("na", (S - 1) * iu.size)
        f, g = 0, []
        for s, pr in enumerate(self.problems):
            F = ca.Function("scenario", [pr.nlp["x"], pr.nlp["p"]], [pr.nlp["f"], pr.nlp["g"]])
            fs, gs = F(X[s], P[s])
            f += self.weights[s] * fs
            g.append(gs)
        for s in range(1, S):
            g.append(X[s][iu.tolist()] - X[0][iu.tolist()] - C[(s - 1) * iu.size: s * iu.size])
        nlp = {"x": ca.vertcat(*X), "p": ca.vertcat(*P, C), "f": f, "g": ca.vertcat(*g)}
        self.n_g = int(nlp["g"].numel())
        self.solver = _nlpsol(nlp, replace(options, solver="ipopt"), pr0.K, pr0.d, pr0.nu, self.n_g)
        self.options = options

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

    def _split(self, v: np.ndarray, n: int, s: int) -> np.ndarray:
        return v[s * n:(s + 1) * n]

    def shift(self, raw: dict, n: int) -> dict:
        """Every scenario's primal/dual start shifted by ``n`` intervals (:meth:`CollocationProblem.shift`)."""
        out = {key: raw[key].copy() for key in raw}
        for s, pr in enumerate(self.problems):
            part = {"x": self._split(raw["x"], self.nw, s), "lam_x": self._split(raw["lam_x"], self.nw, s),
                    "lam_g": self._split(raw["lam_g"], self.ng, s)}
            sh = pr.shift(part, n)
            out["x"][s * self.nw:(s + 1) * self.nw] = sh["x"]
            out["lam_x"][s * self.nw:(s + 1) * self.nw] = sh["lam_x"]
            out["lam_g"][s * self.ng:(s + 1) * self.ng] = sh["lam_g"]
        return out

    def solve(self, x0, ref, *, t0=0.0, x_final=(0.0, 0.0), terminal_weights=(0.0, 0.0),
              input_limit=None, start=None):
        """Solve the tree from x0 at t0; ``ref`` (the belief's window) is not used: each scenario
        samples its own reference (u_r, u_ff of its model) at t0."""
        ff = self.options.feedforward
        refs, args = [], []
        for s, (pr, rf) in enumerate(zip(self.problems, self.references)):
            w = pr.reference_samples(rf, t0)
            st = None
            if start is not None:
                st = {"x": self._split(start["x"], self.nw, s)}
                if "lam_g" in start:
                    st["lam_g"] = self._split(start["lam_g"], self.ng, s)
                    st["lam_x"] = self._split(start["lam_x"], self.nw, s)
            refs.append(w)
            args.append(pr.arguments(x0, w, x_final=x_final, terminal_weights=terminal_weights,
                                     input_limit=input_limit, start=st))
        ns = self.n_shared
        offs = []
        for s in range(1, self.S):
            du = (refs[0].points[:ns, :, 3] - refs[s].points[:ns, :, 3]) if ff else np.zeros((ns, self.d))
            offs.append(du if self.nu == self.d else du @ self.problems[0].B[1:, None])
        cat = lambda key: np.concatenate([np.broadcast_to(np.asarray(a[key], float), (n,)).ravel()
                                          for a, n in zip(args, [self.nw] * self.S)])
        p = np.concatenate([a["p"] for a in args] + [o.ravel() for o in offs])
        lam_g0 = np.concatenate([np.broadcast_to(np.asarray(a["lam_g0"], float), (self.ng,)) for a in args]
                                + [np.zeros(self.n_g - self.S * self.ng)])
        if start is not None and "lam_g" in start:
            lam_g0[self.S * self.ng:] = start["lam_g"][self.S * self.ng:]
        w0 = _time.perf_counter()
        res = self.solver(x0=cat("x0"), p=p, lbx=cat("lbx"), ubx=cat("ubx"), lbg=0.0, ubg=0.0,
                          lam_x0=cat("lam_x0"), lam_g0=lam_g0)
        wall = _time.perf_counter() - w0
        st = self.solver.stats()
        stats = {"status": _status("ipopt", st), "success": bool(st["success"]),
                 "iterations": int(st["iter_count"]), "wall_time": wall, "scenarios": self.S}
        if not st["success"]:
            if not self.fallback:
                raise SolverError("ipopt", stats["status"], f"after {stats['iterations']} iterations (scenario tree)")
            return self._nominal(x0, refs[0], t0, x_final, terminal_weights, input_limit, stats)
        x, lg, lx = (np.asarray(res[k], float).ravel() for k in ("x", "lam_g", "lam_x"))
        sol = self.problems[0].solution(x[:self.nw], lg[:self.ng], lx[:self.nw], float(res["f"]), refs[0], t0, stats)
        sol.raw = {"x": x, "lam_g": lg, "lam_x": lx}
        return sol


@register("mpc-robust")
class RobustMPC(MPC):
    """Multi-stage MPC over a grid of tissue models: the applied force shared, each scenario its own future.

    Args:
        scenario_scale: (lo, hi), the range of the factors on the belief's alpha and beta.
        scenario_points: factors per axis (log-spaced; n x n scenarios; odd n includes the belief).
        scenarios: explicit ((alpha factor, beta factor), ...) instead of the grid; 1..50.
        tree_fallback: a re-plan whose tree IPOPT does not solve is planned on the nominal
            scenario alone (``mpc``'s problem, counted in ``info()["tree_fallbacks"]``) instead of
            ending the run with a SolverError. With noisy state estimates the stacked NLP can stall
            (IPOPT: Search_Direction_Becomes_Too_Small) short of tol = 1e-10.
        Every other option is :class:`~controllers.mpc.MPC`'s (solver: IPOPT on the stacked NLP).
    """

    def __init__(self, *, scenario_scale: tuple[float, float] = (0.5, 2.0), scenario_points: int = 3,
                 scenarios: tuple | None = None, prediction_horizon: float = 1.0, applied_horizon: float = 1.0,
                 control_interval: float = 0.01, control: str = "hold", feedforward: bool = True,
                 input_limit: float | None = None, terminal_weights: tuple[float, float] = (0.0, 0.0),
                 estimator: str = "ekf", ekf: EKFSettings = EKFSettings(), warm_start: str = "primal_dual", degree: int = 3,
                 scheme: str = "radau", tol: float = 1e-10, max_iter: int = 500,
                 tree_fallback: bool = True) -> None:
        self.grid = scenario_grid(scenario_scale, scenario_points, scenarios)  # bad input before any work
        if not isinstance(tree_fallback, bool):
            raise ConfigError("tree_fallback", tree_fallback, "allowed: true or false")
        self.tree_fallback = tree_fallback
        MPC.__init__(self, prediction_horizon=prediction_horizon, applied_horizon=applied_horizon,
                     control_interval=control_interval, control=control, feedforward=feedforward,
                     input_limit=input_limit, terminal_weights=terminal_weights, estimator=estimator, ekf=ekf,
                     warm_start=warm_start, degree=degree, scheme=scheme, tol=tol, max_iter=max_iter,
                     solver="ipopt", mode="converged")
        self.scenario_scale = tuple(float(v) for v in scenario_scale)
        self.scenario_points = scenario_points

    def check(self, scenario) -> None:
        super().check(scenario)
        if scenario.model_tissue is not None:
            raise ConfigError("model_tissue", scenario.belief_record.name,
                              "allowed: the exponential model for mpc-robust (its scenarios scale alpha, beta)")

    def reset(self, scenario) -> None:
        super().reset(scenario)
        b = scenario.belief
        models = [replace(b, alpha=a * b.alpha, beta=f * b.beta) for a, f in self.grid]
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
        self._problem = trees[self.transcription]
        self._problem_cold = trees[self._cold]
        if self.transcription.feedforward:  # the applied force is scenario 1's u_ff + delta
            t_mid = np.minimum(sample_times(self._n, self._dt), self._reference.spec.t_final)
            self._uff = feedforward_force(refs[0], t_mid)

    def resolve(self, i: int, *, solver: str = "ipopt"):
        raise NotImplementedError("mpc-robust: no single-problem re-solve (the plan is a scenario tree's)")

    def info(self) -> dict[str, Any]:
        out = super().info()
        out.update({"scenarios": [list(p) for p in self.grid], "scenario_scale": list(self.scenario_scale),
                    "scenario_points": self.scenario_points, "n_shared_intervals": max(1, self.n_applied_intervals),
                    "tree_fallback": self.tree_fallback,
                    "tree_fallbacks": sum(1 for s in self.solves if s.get("fallback"))})
        return out
