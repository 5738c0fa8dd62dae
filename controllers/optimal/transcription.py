"""Direct collocation of the tracking problem, shared by the optimal open loop and MPC (Sec. IV-C, IV-D).

The problem (Eq. 12, with J of Eq. 4 and the dynamics of Eq. 3)::

    min_u  int_{t0}^{t0+T} q1 (x1 - x1r)^2 + q2 (x2 - x2r)^2 + rho (u - u_r)^2 dt  [+ Phi(x(t0+T))]
    s.t.   x' = f(x) + g(x) u,   x(t0) = x0,   [x(t0+T) = x_f]   [|u| <= u_max]

The state is the controllers' model's: x = (x1, x2, z_1..z_n) of any tissue model of
:mod:`graspsim.tissues` (n = ``n_internal``; the paper's exponential has none), its dynamics
the model's own ``force`` and ``internal_rate`` evaluated on SX
(:func:`graspsim.tissues.dynamics.casadi_rates`, Eq. 1-3 with the model's force). The cost
weighs the jaw's state only; x_f and Phi are on (x1, x2), the internal states are free at the end.

Model values as parameters: the model's ``packed()`` vector, m and d, and the state scaling
S, are entries of the NLP's parameter vector p, not constants of the graph. A problem is
built once per **structure** (model name and n_internal, K, h, the options, the weights with
rho resolved: :func:`structure_key`) and :meth:`CollocationProblem.bind` /
:func:`problem` give it for other values with no rebuild (an adaptive MPC's re-plans).

Scheme
------
* Uniform mesh of ``K`` intervals of length ``h = control_interval`` (default 10 ms);
  ``h`` is a whole number of sample periods.
* The plan is a **correction on top of the feedforward** (``feedforward=True``, default):
  u(t) = u_ff(t) + delta(t), u_ff being Eq. 1 along the reference
  (:func:`graspsim.controllers.feedback.feedforward.feedforward_force`), and the NLP is written in
  the deviation from the reference, z = (x - x_r) / S, with dynamics
  f(x_r + S z, u_ff + delta) - f(x_r, u_ff) (x_r' = f(x_r, u_ff) by Eq. 1; x_r includes
  z_r, the model's internal states driven along the reference from rest, and u_ff is Eq. 1
  with the model's force, both from :func:`graspsim.controllers.feedback.feedforward.feedforward`). These vanish
  exactly at z = 0, delta = 0: **the feedforward is a feasible point of the NLP**, so the optimum
  can only cost less, and the corners of the reference (kinks of u_ff) stay out of the
  polynomials the collocation fits (the smooth correction and deviation are fitted instead;
  without this, u_ff's kinks inside an interval put ~1e-4 m/s between the NLP's state and
  the simulated one). ``feedforward=False`` optimises u and x themselves.
* The control values (``control``): ``"collocation"``: one value per collocation point
  (d per interval), the plan between them the interval's Lagrange interpolant of degree
  d - 1; ``"hold"``: one value per interval. Either way the runner gets **one force per
  sample**: u_ff at the sample's midpoint (the feedforward controller's table, so delta = 0
  is that controller exactly) plus delta at the midpoint (:func:`sample_plan`).
* The state (deviation) is a Lagrange polynomial of degree ``d = 3`` on each interval through
  the interval's start and ``d`` Radau (default) or Legendre points; the dynamics
  are enforced at the collocation points; continuity joins the intervals.
  Radau-IIA of degree 3 is order 5 in ``h`` on smooth stretches.
* The integrand (:func:`graspsim.cost.stage_cost`) is integrated with the
  collocation quadrature weights ``B``; the reference x_r, u_r (Eq. 5) and u_ff are
  evaluated at the collocation and mesh points (:class:`ReferenceWindow`)
  and passed as **parameters**, as are the initial state and the model's values: the solver
  is built once per structure (K, h, scheme, control, terminal condition, weights, the model's
  name and number of internal states) and reused for every solve (MPC re-plans, OLOPT sweeps,
  other values of the model).

Why (measured on the paper's liver at 0.1 ms): one force held per 10 ms interval
without the feedforward gave J = 6.309e-7 > the feedforward's 6.185e-7; its excess over the
continuous optimum (5.982e-7, the indirect BVP) falls as h^2 (+32 %, +5.4 %, +1.2 %, +0.18 %
at h = 20, 10, 5, 2 ms), while the solver tolerance (1e-10 to 1e-12), the scheme (Legendre)
or the degree (5) change it by < 1e-5, and the runner's rectangle rule differs from the NLP's
quadrature by 5e-4 (O(dt): 5.8e-3, 5.0e-4, 4.9e-5 at dt = 1, 0.1, 0.01 ms, the same for
every plan). Now: 5.985e-7 (``"collocation"``) and 5.985e-7 (``"hold"``, 7e-6 higher).

Scaling: the decision states are (x1 - x1r) / max_position, (x2 - x2r) / max_velocity and
(z_i - z_ri) / peak_force (x / S without the feedforward; S of the belief's TissueParams, an
NLP parameter: the internal states are scaled by the actuator's force, as QLV's are force
memories in N), the force is in N, and
the objective is J / rho (N^2 s), so the solver's tolerance ``tol`` (default 1e-10)
applies to O(1) quantities.

Layout and solvers
------------------
Variables and constraints are ordered stage by stage, as a multi-stage optimal-control
problem: ``w = [z_0, u_0, zc_0, z_1, u_1, zc_1, ..., z_K]`` (z_k the scaled mesh state,
u_k the nu control values of interval k (nu = d or 1), zc_k the nx d scaled collocation
states) and
``g = [cont_0, coll_0, x(t0) - x0, cont_1, coll_1, ..., (x(t0+T) - x_f)]`` with continuity
written as the "gap-closing" ``z_{k+1} - sum_r D_r z_kr``. That is the structure fatrop
needs (state z_k, "control" (u_k, zc_k) of nu + 2d, path rows coll_k), and it keeps the KKT
matrix banded for the others. ``TranscriptionOptions.solver`` picks the NLP solver:

* ``"ipopt"`` (default here, OLOPT's): IPOPT with MUMPS on the sparse KKT system;
* ``"fatrop"``: CasADi's fatrop plugin, an IPOPT-like filter interior point that factors
  the KKT system by a Riccati recursion over the stages (manual structure N = K,
  nx = 2 + n, nu = nu + nx d). On MPC's problem (K = 100, d = 3) it does the same iterations as
  IPOPT at about 40 % of IPOPT's time per solve, and lands on IPOPT's optimum to ~1e-10
  (MPC's default);
* ``"sqp"``: ``sqpmethod`` with exact Hessian and the ``qrqp`` QP solver (sparse QR): about
  70 % of IPOPT's time per warm solve; its QP tolerances leave ~1e-6 N in u when a bound is
  active.

Costates: with the collocation residual written as ``h f(x_j, u_j) - h x'(t_j)`` (less
``h x_r'(t_j)`` in the deviation form, which leaves its derivatives unchanged), the
Lagrangian of the NLP is a quadrature of the continuous one, ``J + int lambda^T (f - x') dt``,
so the Pontryagin costate at collocation point j is (Radau/Gauss costate mapping)
``lambda(t_j) = S^-1 mu_j / (c B_j)`` with ``mu_j`` IPOPT's multiplier of that residual,
``S`` the state scaling and ``c = 1/rho`` the objective scaling (:meth:`CollocationProblem.solve`)
(the multipliers of IPOPT and fatrop agree; those of ``"sqp"`` to its QP tolerance).
Stationarity in the control values is then Eq. 23 at each collocation point (``"collocation"``)
or its B-weighted mean over the interval (``"hold"``): :func:`graspsim.verification.pontryagin_residual`.
"""

from __future__ import annotations

import copy
import functools
import threading
import time as _time
from dataclasses import dataclass, field, replace

import casadi as ca
import numpy as np

from graspsim import tissues
from graspsim.controllers.feedback.feedforward import feedforward, feedforward_force, feedforward_table
from graspsim.controllers.optimal.codegen import CODEGEN, compiled_all
from graspsim.cost import stage_cost
from graspsim.errors import ConfigError, SolverError, require_choice, require_positive
from graspsim.params import CostWeights, TissueParams
from graspsim.reference import Reference
from graspsim.tissues.base import TissueRecord
from graspsim.tissues.dynamics import casadi_rates

SCHEMES = ("radau", "legendre")
CONTROLS = ("collocation", "hold")
SOLVERS = ("ipopt", "fatrop", "sqp")
TERMINALS = ("fixed", "free")
SHARED_TABLES = 8
"""Reference tables a bound problem keeps (:meth:`CollocationProblem.shared_reference_table`): a
re-plan inside the mesh interval needs one per phase."""
NREF = 4
"""Reference values per collocation point before the model's internal states: x1r [m], x2r [m/s],
u_r [N] (Eq. 5), u_ff [N] (Eq. 1); then z_r1..z_rn (the model's units, N for QLV)."""


@dataclass(frozen=True)
class TranscriptionOptions:
    """Structure and solver settings of the collocation problem."""

    control_interval: float = 0.01
    """h: mesh interval in [s]; a multiple of the sample period."""
    control: str = "collocation"
    """``"collocation"``: one force per collocation point (d per interval), the plan between them
    the interval's Lagrange interpolant of degree d - 1, applied sample by sample; ``"hold"``: one
    force per interval, held over its samples (kept for comparison)."""
    feedforward: bool = True
    """Optimise a correction delta on top of Eq. 1 along the reference, u(t) = u_ff(t) + delta(t)
    (:func:`graspsim.controllers.feedback.feedforward.feedforward_force`): delta = 0, the feedforward
    controller's own plan, is then feasible; False: optimise u(t) itself."""
    degree: int = 3
    """Collocation points per interval (polynomial degree of the state)."""
    scheme: str = "radau"
    """Collocation points: ``"radau"`` (Radau IIA, ends on the mesh point) or ``"legendre"``."""
    terminal: str = "free"
    """``"fixed"``: x(t0 + T) = x_f (Eq. 18); ``"free"``: floating end with terminal cost Phi (Eq. 24)."""
    tol: float = 1e-10
    """IPOPT ``tol`` on the scaled problem (objective J/rho ~ O(1) N^2 s, states O(1))."""
    max_iter: int = 500
    """IPOPT iteration limit."""
    warm_start: bool = False
    """Build the solver for warm starts (IPOPT/fatrop: ``warm_start_init_point``, small mu_init)."""
    solver: str = "ipopt"
    """NLP solver: ``"ipopt"`` (MUMPS), ``"fatrop"`` (structure-exploiting interior point) or
    ``"sqp"`` (CasADi ``sqpmethod``, exact Hessian, ``qrqp`` QPs); see :func:`_nlpsol`."""
    codegen: str = "off"
    """How the solver evaluates the NLP's functions (objective, constraints, their derivatives):
    ``"off"``, CasADi's virtual machine; ``"c"``, their generated C compiled once per structure and
    machine (:mod:`graspsim.controllers.optimal.codegen`), the same numbers to the bit."""

    def __post_init__(self) -> None:
        require_positive("control_interval", self.control_interval)
        if not isinstance(self.degree, int) or not 1 <= self.degree <= 9:
            raise ConfigError("degree", self.degree, "allowed: an integer in 1..9")
        require_choice("scheme", self.scheme, SCHEMES)
        require_choice("control", self.control, CONTROLS)
        if not isinstance(self.feedforward, bool):
            raise ConfigError("feedforward", self.feedforward, "allowed: true or false")
        require_choice("terminal", self.terminal, TERMINALS)
        require_positive("tol", self.tol)
        require_choice("solver", self.solver, SOLVERS)
        if not isinstance(self.max_iter, int) or self.max_iter < 1:
            raise ConfigError("max_iter", self.max_iter, "allowed: an integer >= 1")
        require_choice("codegen", self.codegen, CODEGEN)


def collocation_coefficients(degree: int, scheme: str):
    """(tau (d+1,), C (d+1, d+1), D (d+1,), B (d+1,)) of the Lagrange basis on [0, 1].

    tau[0] = 0 is the interval start; C[r, j] = dl_r/dtau at tau_j, D[r] = l_r(1),
    B[j] = int_0^1 l_j (B[0] = 0). As in CasADi's ``direct_collocation.py`` example.
    """
    tau = np.append(0.0, ca.collocation_points(degree, scheme))
    n = degree + 1
    C = np.zeros((n, n))
    D = np.zeros(n)
    B = np.zeros(n)
    for j in range(n):
        p = np.poly1d([1.0])
        for r in range(n):
            if r != j:
                p *= np.poly1d([1.0, -tau[r]]) / (tau[j] - tau[r])
        D[j] = p(1.0)
        dp = np.polyder(p)
        for r in range(n):
            C[j, r] = dp(tau[r])
        B[j] = np.polyint(p)(1.0)
    return tau, C, D, B


@dataclass
class CollocationSolution:
    """One solve. Times in [s] from t0, states (x1 [m], x2 [m/s]), forces in [N]."""

    t_mesh: np.ndarray
    """Mesh times t0 + k h, (K+1,)."""
    x_mesh: np.ndarray
    """States (x1 [m], x2 [m/s], z_1..z_n) at the mesh times, (K+1, nx)."""
    t_colloc: np.ndarray
    """Collocation times, (K, d)."""
    x_colloc: np.ndarray
    """States at the collocation points, (K, d, nx)."""
    u: np.ndarray
    """Force at the collocation points, u_ff + delta (or u itself), (K, d)."""
    control: np.ndarray
    """The NLP's control values: (K, d) per collocation point or (K, 1) held; delta if
    ``feedforward`` else u. :func:`sample_plan` turns them into a force per sample."""
    u_ref_colloc: np.ndarray
    """u_r at the collocation points, (K, d)."""
    u_ff_colloc: np.ndarray
    """u_ff of Eq. 1 along the reference at the collocation points (0 without ``feedforward``), (K, d)."""
    costate: np.ndarray
    """Pontryagin costates lambda(t_kj) from the NLP multipliers, (K, d, nx)."""
    objective: float
    """J of Eq. 4 over the horizon by the collocation quadrature (+ Phi), unscaled."""
    weights: np.ndarray
    """Quadrature weights B_j of the collocation points on [0, 1], (d,); they sum to 1."""
    stats: dict
    """status, success, iterations, wall_time [s]."""
    control_kind: str = "collocation"
    """``TranscriptionOptions.control`` of the problem that gave this solution."""
    raw: dict = field(repr=False, default_factory=dict)
    """Scaled x, lam_g, lam_x of the NLP (for warm starts)."""


@dataclass(frozen=True)
class ReferenceWindow:
    """The reference over a horizon of K intervals, as the NLP's parameters take it.

    ``window[j:k]`` (or ``window.window(j, k - j)``) is intervals j..k-1 with their k - j + 1
    mesh points; ``points, mesh = window`` unpacks it.
    """

    points: np.ndarray
    """(K, d, NREF + n): x1r [m], x2r [m/s], u_r [N], u_ff [N], z_r1..z_rn at the collocation points."""
    mesh: np.ndarray
    """(K+1, NREF + n): the same at the mesh points t0 + k h."""

    def __iter__(self):
        return iter((self.points, self.mesh))

    def __len__(self) -> int:
        return self.points.shape[0]

    def __getitem__(self, s: slice) -> "ReferenceWindow":
        if not isinstance(s, slice) or s.step not in (None, 1):
            raise TypeError("a ReferenceWindow is sliced by intervals, window[j:k]")
        j, k, _ = s.indices(len(self))
        return ReferenceWindow(self.points[j:k], self.mesh[j : max(j, k) + 1])

    def window(self, j: int, n_intervals: int) -> "ReferenceWindow":
        """Intervals j .. j + n_intervals - 1 (and their n_intervals + 1 mesh points)."""
        return self[j : j + n_intervals]


class CollocationProblem:
    """The NLP of one structure, built once; :meth:`solve` for any x0, t0, reference and model values.

    Args:
        tissue: the controllers' belief as a :class:`~graspsim.params.TissueParams`: the jaw's
            mass m and damping d, and the scales (max_position, max_velocity, peak_force) of S;
            with ``model=None`` also the exponential law (alpha, beta) of Eq. 1.
        weights: the cost weights of Eq. 4 (rho resolved on ``tissue`` when not given).
        n_intervals: K.
        options: the structure and solver settings.
        model: the belief's tissue law, any :mod:`graspsim.tissues` record (its n internal states
            make the state (p, v, z_1..z_n)); None: the exponential law of ``tissue``.

    The structure (the model's name and n_internal, K, h, options, the weights) is built into the
    NLP; the model's values (``model.packed()``, m, d) and the scaling S are entries of its
    parameter vector p (:attr:`model_parameters`, :attr:`scale_parameters`), so :meth:`bind`
    gives the same built NLP for other values with no rebuild.
    """

    def __init__(
        self,
        tissue: TissueParams,
        weights: CostWeights,
        n_intervals: int,
        options: TranscriptionOptions = TranscriptionOptions(),
        *,
        model: TissueRecord | None = None,
    ) -> None:
        if not isinstance(n_intervals, (int, np.integer)) or n_intervals < 1:
            raise ConfigError("n_intervals", n_intervals, "allowed: an integer >= 1")
        record = model_record(tissue, model)
        self.weights, self.options = weights, options
        self.structure = structure_key(tissue, weights, n_intervals, options, model)
        """What the built NLP depends on: (model name, n_internal, len(packed), K, options, weights)."""
        self.model_name = record.model
        self.n_internal = n = record.n_internal
        self.nx = nx = 2 + n
        """State dimension 2 + n_internal: (x1 [m], x2 [m/s], z_1..z_n)."""
        self.nref = nref = NREF + n
        """Reference values per point: x1r, x2r, u_r, u_ff, z_r1..z_rn."""
        self._state_cols = np.r_[0, 1, NREF + np.arange(n)].astype(int)
        """Columns of the state x_r = (x1r, x2r, z_r) in a reference row."""
        tm = tissues.model_of(record)
        self.K = K = int(n_intervals)
        self.h = h = float(options.control_interval)
        d = options.degree
        self.d = d
        self.tau, C, D, B = collocation_coefficients(d, options.scheme)
        self.B = B
        q1, q2, rho = weights.position, weights.velocity, weights.rho(tissue)
        self.rho = rho
        self.obj_scale = c = 1.0 / rho
        n_prm = record.packed().size
        self.n_model = n_prm + 2
        self._bind_values(tissue, model)

        # ---- one interval, symbolic in SX; mapped over the K intervals below ----
        self.nu = nu = d if options.control == "collocation" else 1  # control values per interval
        zk = ca.SX.sym("zk", nx)  # scaled state at the interval start
        zc = ca.SX.sym("zc", nx, d)  # scaled states at the collocation points
        uk = ca.SX.sym("uk", nu)  # control values of the interval [N]: one per point, or one held
        zn = ca.SX.sym("zn", nx)  # scaled state at the next mesh point
        rk = ca.SX.sym("rk", nref, d)  # (x1r, x2r, u_r, u_ff, z_r) at the collocation points
        th = ca.SX.sym("theta", self.n_model)  # the model's values: packed(), m, d
        Sv = ca.SX.sym("S", nx)  # the state scaling
        prm, m_, d_ = th[:n_prm], th[n_prm], th[n_prm + 1]

        def f(x, u):  # Eq. 1-3 with the model's force and internal rates (graspsim.tissues)
            return casadi_rates(tm, n, x, u, prm, m_, d_)

        hSinv = h / Sv  # h S^-1, once per interval (and 1/m once, by the CSE below)
        pts = [zk] + [zc[:, j] for j in range(d)]
        coll, cost = [], 0
        ff = options.feedforward
        for j in range(1, d + 1):
            zp = sum(C[r, j] * pts[r] for r in range(d + 1))  # h z'(t_j)
            col = rk[:, j - 1]
            xr = ca.vertcat(col[0:2], col[NREF:]) if n else col[0:2]
            ur, uff = col[2], col[3]
            uj = uk[j - 1 if nu == d else 0]
            if ff:  # z = (x - x_r)/S, u = u_ff + delta; x_r' = f(x_r, u_ff) by Eq. 1
                e = Sv * pts[j]
                uj = uff + uj
                rhs = f(xr + e, uj) - f(xr, uff)
            else:  # z = x/S
                e = Sv * pts[j] - xr
                rhs = f(Sv * pts[j], uj)
            coll.append(rhs * hSinv - zp)
            cost += c * h * B[j] * stage_cost(e[0], e[1], uj - ur, q1, q2, rho)
        cont = sum(D[r] * pts[r] for r in range(d + 1)) - zn
        # common subexpressions merged (1/m of each f call, the model's parameter products): with the
        # model's values as symbols they are no longer folded into constants
        outs = ca.cse([ca.horzcat(*coll), cont, cost])
        interval = ca.Function("interval", [zk, zc, uk, zn, rk, th, Sv], outs)
        mapped = interval.map(K)

        # ---- decision variables, stage by stage: w = [z_0, u_0, zc_0, z_1, u_1, zc_1, ..., z_K] ----
        # (the layout of a multi-stage OCP: state z_k (nx), "controls" (u_k, zc_k) (nu + nx d); fatrop's
        # structure detection needs it, and it keeps the KKT matrix banded for every solver)
        ns = nx + nu + nx * d  # variables per stage
        Zs = [ca.SX.sym(f"z{k}", nx) for k in range(K + 1)]
        Us = [ca.SX.sym(f"u{k}", nu) for k in range(K)]
        ZCs = [ca.SX.sym(f"zc{k}", nx, d) for k in range(K)]
        w = ca.vertcat(*[v for k in range(K) for v in (Zs[k], Us[k], ca.vec(ZCs[k]))], Zs[K])
        base = ns * np.arange(K)[:, None]
        self._iZ = np.vstack([base + np.arange(nx), ns * K + np.arange(nx)[None, :]])  # (K+1, nx)
        self._iU = base + nx + np.arange(nu)  # (K, nu)
        self._iZC = base + nx + nu + np.arange(nx * d)  # (K, nx d): point-major (x1, x2, z) per point

        # ---- parameters: initial state, terminal target/weights, reference ends, model, scaling, reference ----
        P_x0 = ca.SX.sym("x0", nx)
        P_xf = ca.SX.sym("xf", 2)
        P_phi = ca.SX.sym("phi", 2)
        P_xr0 = ca.SX.sym("xr0", nx)  # x_r(t0)
        P_xrK = ca.SX.sym("xrK", nx)  # x_r(t0 + K h)
        P_th = ca.SX.sym("theta", self.n_model)
        P_S = ca.SX.sym("S", nx)
        P_ref = ca.SX.sym("ref", nref * d, K)
        p = ca.vertcat(P_x0, P_xf, P_phi, P_xr0, P_xrK, P_th, P_S, ca.vec(P_ref))
        off0, offK = (P_xr0, P_xrK) if ff else (0, 0)  # x = S z + offset at the ends
        self.initial_state_parameters = slice(0, nx)
        """Where x0 (m, m/s, z) sits in the NLP's parameter vector p."""
        i_th = 4 + 3 * nx
        self.model_parameters = slice(i_th, i_th + self.n_model)
        """Where the model's values (``packed()``, m [kg], d [kg/s]) sit in p."""
        self.scale_parameters = slice(i_th + self.n_model, i_th + self.n_model + nx)
        """Where the state scaling S sits in p."""

        # ---- constraints, stage by stage: [cont_0, coll_0, init, cont_1, coll_1, ...] (+ terminal) ----
        # continuity is written z_{k+1} - sum_r D_r z_kr ("gap closing" x_{k+1} - F(x_k, u_k), fatrop's form)
        coll_all, cont_all, cost_all = mapped(
            ca.horzcat(*Zs[:K]), ca.horzcat(*ZCs), ca.horzcat(*Us), ca.horzcat(*Zs[1:]),
            ca.horzcat(*[ca.reshape(P_ref[:, k], nref, d) for k in range(K)]), P_th, P_S,
        )
        g_coll = ca.reshape(coll_all, nx * d, K)  # column k: interval k's residuals, point-major
        g = []
        for k in range(K):
            g += [-cont_all[:, k], g_coll[:, k]]
            if k == 0:
                g.append(Zs[0] - (P_x0 - off0) / P_S)
        gb = nx + nx * d  # constraints per stage (+ nx initial-state rows in stage 0)
        off = gb * np.arange(K)[:, None] + nx * (np.arange(K)[:, None] > 0)
        self._igk = off + np.arange(nx)  # (K, nx) continuity rows
        self._igc = off + nx + np.arange(nx * d)  # (K, nx d) collocation rows
        self._ig0 = np.arange(gb, gb + nx)  # initial-state rows
        offK2 = offK[0:2] if ff else 0
        if options.terminal == "fixed":  # Eq. 18 on the jaw (x1, x2); the tissue's states are free
            g.append(Zs[K][0:2] - (P_xf - offK2) / P_S[0:2])

        # ---- objective: J/rho by quadrature + Phi = phi1 (x1-x1f)^2 + phi2 (x2-x2f)^2 ----
        # (x_r(t0 + T) - x_f) first: the two are often equal, and the gradient of a large phi then
        # carries no cancellation (measured: the dual residual at the terminal state 2e-12, not 4e-10)
        eK = P_S[0:2] * Zs[K][0:2] + (offK2 - P_xf)
        phi = P_phi[0] * eK[0] ** 2 + P_phi[1] * eK[1] ** 2
        obj = ca.sum2(cost_all) + c * phi

        nlp = {"x": w, "p": p, "f": obj, "g": ca.vertcat(*g)}
        self.ng = int(sum(gi.numel() for gi in g))
        self.nw = int(w.numel())
        self.nlp = nlp
        """The NLP as CasADi SX expressions, {x, p, f, g} (for methods built on it, e.g. RTI)."""
        self.stage_structure = _stage_structure(K, d, nu, self.ng, nx)
        """Stage sizes of the multi-stage layout: N, nx (N+1), nu (N), ng (N+1) in fatrop's terms."""
        self.solver = _nlpsol(nlp, options, K, d, nu, self.ng, nx)
        self._local = threading.local()

    # ------------------------------------------------------------------ the model's values
    def _bind_values(self, tissue: TissueParams, model: TissueRecord | None) -> None:
        record = model_record(tissue, model)
        self.tissue = tissue
        """The belief's :class:`~graspsim.params.TissueParams` (m, d, the scales; alpha, beta if exponential)."""
        self.model = model
        """The belief's tissue law (a :mod:`graspsim.tissues` record), or None: the exponential of ``tissue``."""
        self.record = record
        """The law the NLP's parameters hold: ``model``, or ``tissue``'s exponential."""
        self.theta = np.concatenate([record.packed(), [tissue.mass, tissue.damping]]).astype(float)
        """The model's entries of p: ``record.packed()``, m [kg], d [kg/s]."""
        # scaled states: (x1 - x1r)/max_position, (x2 - x2r)/max_velocity and (z_i - z_ri)/peak_force
        # (an internal state is a force memory in N, as qlv's; a model whose states are not forces
        # still gets O(1) scaled values as long as they stay within ~the actuator's force range)
        self.S = np.r_[tissue.max_position, tissue.max_velocity, np.full(self.n_internal, tissue.peak_force)]
        self._tables: dict = {}  # shared_reference_table's, of these values (a bound copy starts its own)

    def check_model(self) -> None:
        """:func:`check_model` of the bound belief."""
        check_model(self.tissue, self.model)

    def bind(self, tissue: TissueParams, model: TissueRecord | None = None) -> "CollocationProblem":
        """This built NLP for other model values (the same structure), no rebuild.

        Returns a light copy sharing the solver; its :meth:`solve`, :meth:`reference_table` (u_ff,
        z_r and u_r are the model's) and :meth:`solution` use the new values. A model of another
        structure (name, number of internal states) is a ConfigError.
        """
        rec = model_record(tissue, model)
        if (rec.model, rec.n_internal, rec.packed().size + 2) != (self.model_name, self.n_internal, self.n_model):
            raise ConfigError("model", rec.model,
                              f"allowed: a {self.model_name} model with {self.n_internal} internal states "
                              "(the structure this problem was built for)")
        out = copy.copy(self)
        out._bind_values(tissue, model)
        return out

    def _buffers(self) -> "_SolverIO":
        """This thread's zero-copy argument/result arrays bound to the solver (``Function.buffer``).

        Calling the solver with a dict of numpy arrays converts each to a DM: ~0.5 ms per solve
        at K = 100, a quarter of a warm fatrop solve. The buffer reads and writes these numpy
        arrays in place. One per thread: a buffer owns one solver memory.
        """
        io = getattr(self._local, "io", None)
        if io is None:
            io = self._local.io = _SolverIO(self.solver)
        return io

    # ------------------------------------------------------------------ helpers
    def collocation_times(self, t0: float) -> np.ndarray:
        """(K, d) times of the collocation points from ``t0`` [s]."""
        k = np.arange(self.K)[:, None]
        return t0 + (k + self.tau[None, 1:]) * self.h

    def reference_samples(self, reference: Reference, t0: float) -> ReferenceWindow:
        """The reference over the horizon from ``t0`` [s] (held at its t_final value beyond it)."""
        return self.reference_table(reference, self.K, t0)

    def reference_table(self, reference: Reference, n_mesh: int, offset: float = 0.0) -> ReferenceWindow:
        """The reference over intervals 0..n_mesh-1 of the mesh from t = ``offset``.

        ``.window(j, K)`` is exactly ``reference_samples(reference, offset + j h)`` up to round-off
        in the times ((j + i + tau) h against j h + (i + tau) h): a re-planning controller samples
        the reference once per run (once per phase ``offset`` in [0, h) of its re-plan times on
        the mesh) and slices it.
        """
        k = np.arange(n_mesh + 1)
        return ReferenceWindow(
            _reference_at(reference, offset + (k[:-1, None] + self.tau[None, 1:]) * self.h, self.model),
            _reference_at(reference, offset + k * self.h, self.model),
        )

    def shared_reference_table(self, reference: Reference, n_mesh: int, offset: float = 0.0) -> ReferenceWindow:
        """:meth:`reference_table`, computed once for this bound belief and read-only: every run of a
        sweep on one task shares it (~9 ms a run at K = 100 over 20 s). The last
        :data:`SHARED_TABLES` are kept, and go with the problem."""
        key = (reference, int(n_mesh), float(offset))
        table = self._tables.get(key)
        if table is None:
            table = self.reference_table(reference, n_mesh, offset)
            for a in table:
                a.flags.writeable = False
            if len(self._tables) >= SHARED_TABLES:
                self._tables.pop(next(iter(self._tables)))
            self._tables[key] = table
        return table

    def state_at(self, sol: CollocationSolution, t: float) -> np.ndarray:
        """The planned state (nx,) of ``sol`` at time ``t`` [s]: the collocation polynomial of its interval.

        The state of an interval is the Lagrange polynomial through its start and its d collocation
        points (the transcription's own representation); clipped to the horizon.
        """
        s = (float(t) - float(sol.t_mesh[0])) / self.h
        k = int(min(max(np.floor(s), 0), self.K - 1))
        tau = min(max(s - k, 0.0), 1.0)
        ell = np.ones(self.d + 1)
        for j in range(self.d + 1):
            for r in range(self.d + 1):
                if r != j:
                    ell[j] *= (tau - self.tau[r]) / (self.tau[j] - self.tau[r])
        pts = np.vstack([sol.x_mesh[k][None, :], sol.x_colloc[k]])  # (d+1, nx)
        return ell @ pts

    def initial_guess(self, ref: ReferenceWindow) -> np.ndarray:
        """Scaled w from the reference itself: x = x_r and delta = 0 (the feedforward), or u = u_r."""
        w = np.zeros(self.nw)
        if self.options.feedforward:
            return w  # e = 0, delta = 0: the feedforward, a feasible point of the NLP
        S, cols = self.S, self._state_cols
        Z = ref.mesh[:, cols] / S  # (K+1, nx)
        ZC = (ref.points[..., cols] / S).reshape(self.K, self.nx * self.d)  # point-major (x1, x2, z) per point
        ur = ref.points[:, :, 2]
        U = ur if self.nu == self.d else ur.mean(axis=1, keepdims=True)
        w[self._iZ], w[self._iZC], w[self._iU] = Z, ZC, U
        return w

    def shift(self, raw: dict, n: int) -> dict:
        """Primal/dual start for a horizon ``n`` intervals later: shift, pad with the last interval."""
        def shift_w(v):
            out = v.copy()
            for idx in (self._iZ, self._iZC, self._iU):
                out[idx] = _shift_rows(v[idx], n)
            return out

        out = {"x": shift_w(raw["x"])}
        if "lam_x" in raw:
            out["lam_x"] = shift_w(raw["lam_x"])
        if "lam_g" in raw:
            v = raw["lam_g"]
            lg = v.copy()
            for idx in (self._igc, self._igk):
                lg[idx] = _shift_rows(v[idx], n)
            out["lam_g"] = lg
        return out

    # ------------------------------------------------------------------ solve
    def solve(
        self,
        x0,
        ref: ReferenceWindow,
        *,
        t0: float = 0.0,
        x_final=(0.0, 0.0),
        terminal_weights=(0.0, 0.0),
        input_limit: float | None = None,
        start: dict | None = None,
    ) -> CollocationSolution:
        """Solve from state ``x0`` at ``t0`` over the horizon ``ref`` of :meth:`reference_samples`.

        Args:
            x0: the initial state (x1 [m], x2 [m/s], z_1..z_n) of the model (nx values).
            x_final: x_f of Eq. 18 (``terminal="fixed"``) and the target of Phi, in (m, m/s): the
                jaw's state (the tissue's internal states are free at the end).
            terminal_weights: (phi1 [1/m^2], phi2 [s^2/m^2]) of Phi = phi1 e1^2 + phi2 e2^2 at the end.
            input_limit: |u| <= input_limit [N] at the collocation points (u = u_ff + delta), or None
                for an unconstrained input (Sec. IV-C).
            start: warm start (``x`` and optionally ``lam_g``, ``lam_x``), e.g. :meth:`shift`.

        Raises:
            SolverError: IPOPT did not report success; carries its ``return_status``.
        """
        args = self.arguments(x0, ref, x_final=x_final, terminal_weights=terminal_weights,
                              input_limit=input_limit, start=start)
        io = self._buffers()
        for name, value in args.items():
            io.inputs[name][:] = value
        w0 = _time.perf_counter()
        io.trigger()
        wall = _time.perf_counter() - w0
        res = {name: out.copy() for name, out in io.outputs.items()}
        st = io.buffer.stats()
        stats = {
            "status": _status(self.options.solver, st),
            "success": bool(st["success"]),
            "iterations": int(st["iter_count"]),
            "wall_time": wall,
        }
        if not st["success"]:
            raise SolverError(self.options.solver, stats["status"], f"after {stats['iterations']} iterations")
        return self.solution(res["x"], res["lam_g"], res["lam_x"], float(res["f"][0]), ref, t0, stats)

    def arguments(
        self,
        x0,
        ref: ReferenceWindow,
        *,
        x_final=(0.0, 0.0),
        terminal_weights=(0.0, 0.0),
        input_limit: float | None = None,
        start: dict | None = None,
    ) -> dict:
        """The NLP solver's inputs (p, lbx, ubx, lbg, ubg, x0, lam_x0, lam_g0) of :meth:`solve`'s problem."""
        K, d, nref, cols = self.K, self.d, self.nref, self._state_cols
        pts, mesh = (np.asarray(a, dtype=float) for a in ref)
        if pts.shape != (K, d, nref) or mesh.shape != (K + 1, nref):
            raise ConfigError("ref", (pts.shape, mesh.shape), f"allowed: shapes {(K, d, nref)}, {(K + 1, nref)}")
        x0 = np.asarray(x0, float).ravel()
        if x0.shape != (self.nx,):
            raise ConfigError("x0", x0.tolist(), f"allowed: {self.nx} values (x1, x2"
                              + (f", z_1..z_{self.n_internal})" if self.n_internal else ")"))
        ff = self.options.feedforward
        # parameter layout: column k of P_ref is (x1r, x2r, ur, uff, z_r) per point, point-major
        p_ref = pts.reshape(K, nref * d)  # row k = column k
        uff = pts[:, :, 3] if ff else np.zeros((K, d))
        p = np.concatenate([x0, np.asarray(x_final, float), np.asarray(terminal_weights, float),
                            mesh[0, cols], mesh[K, cols], self.theta, self.S, p_ref.ravel()])
        lbx = -np.inf * np.ones(self.nw)
        ubx = np.inf * np.ones(self.nw)
        if input_limit is not None:
            require_positive("input_limit", input_limit)
            # on the force u_ff + delta at every collocation point (a held delta: at all of them)
            lo, hi = -input_limit - uff, input_limit - uff
            if self.nu == d:
                lbx[self._iU], ubx[self._iU] = lo, hi
            else:
                lbx[self._iU], ubx[self._iU] = lo.max(axis=1, keepdims=True), hi.min(axis=1, keepdims=True)
        args = {"p": p, "lbg": 0.0, "ubg": 0.0, "lbx": lbx, "ubx": ubx, "lam_x0": 0.0, "lam_g0": 0.0}
        if start is None:
            args["x0"] = self.initial_guess(ReferenceWindow(pts, mesh))
        else:
            args["x0"] = start["x"]
            if "lam_g" in start:
                args["lam_g0"] = start["lam_g"]
            if "lam_x" in start:
                args["lam_x0"] = start["lam_x"]
        return args

    def solution(self, x, lam_g, lam_x, f: float, ref: ReferenceWindow, t0: float,
                 stats: dict) -> CollocationSolution:
        """The :class:`CollocationSolution` of the NLP's primal-dual point (x, lam_g, lam_x),
        objective ``f`` (scaled)."""
        K, d = self.K, self.d
        pts, mesh = (np.asarray(a, dtype=float) for a in ref)
        ff = self.options.feedforward
        uff = pts[:, :, 3] if ff else np.zeros((K, d))
        x = np.asarray(x, float).ravel()
        lam_g = np.asarray(lam_g, float).ravel()
        lam_x = np.asarray(lam_x, float).ravel()
        S, cols, nx = self.S, self._state_cols, self.nx
        Z = x[self._iZ] * S + (mesh[:, cols] if ff else 0.0)
        ZC = x[self._iZC].reshape(K, d, nx) * S + (pts[:, :, cols] if ff else 0.0)
        U = x[self._iU]  # (K, nu)
        mu = lam_g[self._igc].reshape(K, d, nx)
        costate = mu / (S * self.obj_scale * self.B[1:, None])
        stats = {**stats, "objective_scaled": float(f)}
        return CollocationSolution(
            t_mesh=t0 + np.arange(K + 1) * self.h,
            x_mesh=Z,
            t_colloc=self.collocation_times(t0),
            x_colloc=ZC,
            u=uff + U,
            control=U,
            u_ref_colloc=pts[:, :, 2].copy(),
            u_ff_colloc=uff.copy(),
            costate=costate,
            objective=float(f) / self.obj_scale,
            weights=self.B[1:].copy(),
            stats=stats,
            control_kind=self.options.control,
            raw={"x": x, "lam_g": lam_g, "lam_x": lam_x},
        )


def _stage_structure(K: int, d: int, nu: int, ng: int, nx: int = 2) -> dict:
    """Stage sizes of :class:`CollocationProblem`'s layout: state z_k (nx), "control" (u_k, zc_k) (nu + nx d),
    path rows coll_k (+ the initial state in stage 0, + the terminal rows in stage K)."""
    ng_end = ng - (K * (nx + nx * d) + nx)
    return {"N": K, "nx": [nx] * (K + 1), "nu": [nu + nx * d] * K + [0],
            "ng": [nx * d + nx] + [nx * d] * (K - 1) + [ng_end]}


def _nlpsol(nlp: dict, options: TranscriptionOptions, K: int, d: int, nu: int, ng: int, nx: int = 2):
    """The CasADi solver of ``nlp`` for ``options.solver`` (stage layout of :class:`CollocationProblem`).

    With ``options.codegen == "c"`` the solver is built twice: once to name the functions it
    evaluates (``nlp_f``, ``nlp_g``, their derivatives), which are then compiled, and again with
    them in its function cache (CasADi's ``cache`` option), where it finds them instead of
    building its own. The solver is the same; only the functions' evaluation is machine code.
    """
    solver = _nlpsol_vm(nlp, options, K, d, nu, ng, nx)
    if options.codegen == "off":
        return solver
    names = solver.get_function()
    fns = compiled_all([solver.get_function(n) for n in names], option="codegen")
    return _nlpsol_vm(nlp, options, K, d, nu, ng, nx, cache=dict(zip(names, fns)))


def _nlpsol_vm(nlp: dict, options: TranscriptionOptions, K: int, d: int, nu: int, ng: int, nx: int = 2,
               cache: dict | None = None):
    """:func:`_nlpsol`'s solver, its functions in CasADi's virtual machine but those of ``cache``."""
    extra = {"cache": cache} if cache else {}
    tol, max_iter = options.tol, options.max_iter
    if options.solver == "ipopt":
        ipopt = {"print_level": 0, "tol": tol, "max_iter": max_iter, "sb": "yes",
                 "hessian_approximation": "exact"}
        if options.warm_start:
            ipopt.update({"warm_start_init_point": "yes", "warm_start_bound_push": 1e-9,
                          "warm_start_mult_bound_push": 1e-9, "mu_init": 1e-6})
        # calc_lam_p off (as fatrop's): nothing reads the parameters' multipliers, and their gradient
        # is NaN where a model's force is not differentiable in its values (0^n ln 0 at contact)
        return ca.nlpsol("colloc", "ipopt", nlp, {"ipopt": ipopt, "print_time": False, "calc_lam_p": False,
                                                  **extra})
    if options.solver == "fatrop":
        fatrop = {"print_level": 0, "tolerance": tol, "max_iter": max_iter}
        if options.warm_start:
            fatrop.update({"mu_init": 1e-6})
        opts = {"structure_detection": "manual", **_stage_structure(K, d, nu, ng, nx), "equality": [True] * ng,
                "fatrop": fatrop, "print_time": False, "expand": True, "calc_lam_p": False, **extra}
        return ca.nlpsol("colloc", "fatrop", nlp, opts)
    opts = {"qpsol": "qrqp", "hessian_approximation": "exact", "max_iter": max_iter, "calc_lam_p": False,
            "tol_pr": tol, "tol_du": tol, "print_header": False, "print_iteration": False,
            "print_status": False, "print_time": False,
            "qpsol_options": {"print_iter": False, "print_header": False, "print_info": False,
                              "error_on_fail": False}, **extra}
    return ca.nlpsol("colloc", "sqpmethod", nlp, opts)


class _SolverIO:
    """A solver's ``Function.buffer`` with its input and output numpy arrays (kept alive here)."""

    def __init__(self, solver: ca.Function) -> None:
        self.buffer, self.trigger = solver.buffer()
        self.inputs = {n: np.zeros(solver.nnz_in(i)) for i, n in enumerate(solver.name_in())}
        self.outputs = {n: np.zeros(solver.nnz_out(i)) for i, n in enumerate(solver.name_out())}
        for i, n in enumerate(solver.name_in()):
            self.buffer.set_arg(i, memoryview(self.inputs[n]))
        for i, n in enumerate(solver.name_out()):
            self.buffer.set_res(i, memoryview(self.outputs[n]))


_UNIFIED = {"SOLVER_RET_SUCCESS": "Solve_Succeeded", "SOLVER_RET_LIMITED": "Maximum_Iterations_Exceeded"}
_FATROP = {0: "Solve_Succeeded", 1: "Maximum_Iterations_Exceeded"}
"""fatrop's return flags (0: converged, 1: iteration limit; measured: max_iter = n stops at n + 1 iterates)."""


def _status(solver: str, stats: dict) -> str:
    """IPOPT's ``return_status``; the other solvers' statuses in IPOPT's words."""
    if solver == "ipopt":
        return stats["return_status"]
    if solver == "fatrop" and stats.get("return_status") in _FATROP:
        return _FATROP[stats["return_status"]]
    uni = stats.get("unified_return_status", "")
    return _UNIFIED.get(uni, f"{uni or 'unknown'} ({stats.get('return_status')})")


def _shift_rows(a: np.ndarray, n: int) -> np.ndarray:
    """Rows n.. of ``a`` moved to the front, the last row repeated to keep the length."""
    if n <= 0:
        return a.copy()
    n = min(n, a.shape[0] - 1)
    return np.concatenate([a[n:], np.repeat(a[-1:], n, axis=0)], axis=0)


def _reference_at(reference: Reference, t: np.ndarray, model: TissueRecord | None = None) -> np.ndarray:
    """(..., NREF + n): x1r, x2r, u_r, u_ff, z_r1..z_rn at times ``t`` [s].

    The exponential law (``model`` None or exponential): held at the t_final values beyond it (the
    reference rests at 0 there). Any other model: u_ff and z_r of
    :func:`graspsim.controllers.feedback.feedforward.feedforward` (Eq. 1 with the model's force, z_r its
    internal states driven along x_r from rest), beyond t_final too (the reference rests at 0,
    the internal states keep relaxing). u_r is Eq. 5 of the belief's alpha, beta
    (``reference.steady_input``), the u_r of the evaluated J when the belief is the truth.
    """
    if model is None or model.model == tissues.DEFAULT:
        tc = np.minimum(t, reference.spec.t_final)
        x1r, x2r, _ = reference.evaluate(tc)
        return np.stack([x1r, x2r, reference.steady_input(tc), feedforward_force(reference, tc)], axis=-1)
    x1r, x2r, _ = reference.evaluate(t)
    ff = feedforward(reference, t, model)
    return np.concatenate([np.stack([x1r, x2r, reference.steady_input(t), ff.u], axis=-1), ff.z], axis=-1)


def sample_matrix(options: TranscriptionOptions, per: int) -> np.ndarray:
    """(per, nu): weights of one interval's control values at the midpoints of its ``per`` samples.

    ``"collocation"``: the Lagrange basis of degree d - 1 through the collocation points tau_j,
    evaluated at tau = (s + 1/2) / per, s = 0..per-1 (the force held over a sample is the
    interpolant's mean over it to O(dt^2), as the feedforward's midpoint rule); ``"hold"``: ones.
    """
    return _sample_matrix(options.control, options.degree, options.scheme, int(per))


@functools.lru_cache(maxsize=32)
def _sample_matrix(control: str, degree: int, scheme: str, per: int) -> np.ndarray:
    if control == "hold":
        return np.ones((per, 1))
    tau = np.asarray(ca.collocation_points(degree, scheme), float)
    ts = (np.arange(per) + 0.5) / per
    M = np.ones((per, tau.size))
    for j in range(tau.size):
        for r in range(tau.size):
            if r != j:
                M[:, j] *= (ts - tau[r]) / (tau[j] - tau[r])
    return M


def sample_plan(options: TranscriptionOptions, control: np.ndarray, per: int) -> np.ndarray:
    """(K per,): the control values (K, nu) of a solution as one value per sample period."""
    return (np.asarray(control, float) @ sample_matrix(options, per).T).ravel()


def feedforward_samples(options: TranscriptionOptions, reference: Reference, n: int, sample_period: float,
                        model: TissueRecord | None = None) -> np.ndarray:
    """(n,) u_ff of Eq. 1 at the sample midpoints (the feedforward controller's table; held at its
    t_final value beyond it), or zeros without ``feedforward``: the plan is this plus :func:`sample_plan`.

    ``model``: the belief's tissue law (``Scenario.model_tissue``; None: the exponential of the
    reference's belief), whose force Eq. 1 takes.
    """
    if not options.feedforward:
        return np.zeros(n)
    return feedforward_table(reference, n, sample_period, model).copy()  # the process's table, this run's copy


def model_record(tissue: TissueParams, model: TissueRecord | None = None) -> TissueRecord:
    """The belief's tissue law: ``model``, or the exponential law of ``tissue`` (Eq. 1)."""
    if model is None:
        return tissue.law
    if not isinstance(model, TissueRecord):
        raise ConfigError("model", model, "allowed: a graspsim.tissues record or None")
    return model


@functools.lru_cache(maxsize=16)
def _curvature(name: str, n_internal: int, n_prm: int) -> ca.Function:
    """d^2 x'/dx^2 of a model as a CasADi Function of (x, u, packed values, m, d)."""
    model = tissues.get(name)
    x, u = ca.SX.sym("x", 2 + n_internal), ca.SX.sym("u")
    prm, m, d = ca.SX.sym("prm", n_prm), ca.SX.sym("m"), ca.SX.sym("d")
    rates = casadi_rates(model, n_internal, x, u, prm, m, d)
    return ca.Function("curvature", [x, u, prm, m, d], [ca.jacobian(ca.jacobian(rates, x), x)])


def check_model(tissue: TissueParams, model: TissueRecord | None = None) -> None:
    """ConfigError if the belief's second derivatives are not finite at rest (p = v = 0, z = 0).

    OLOPT's and MPC's solvers take the exact Hessian of the Lagrangian, and every plan passes
    through the rest state (the reference starts and ends there). ``hunt-crossley`` with n < 2
    fails this: max(p, 0)^n has the curvature n (n - 1) p^(n - 2), infinite at contact (the
    solver would stop on Invalid_Number_Detected).
    """
    rec = model_record(tissue, model)
    fn = _curvature(rec.model, rec.n_internal, rec.packed().size)
    H = np.asarray(fn(rec.rest_state(), 0.0, rec.packed(), tissue.mass, tissue.damping), dtype=float)
    if not np.all(np.isfinite(H)):
        raise ConfigError("--model-tissue", rec.model,
                          "allowed: a model twice differentiable at rest for OLOPT and MPC (their "
                          "solvers take exact second derivatives; hunt-crossley needs n >= 2)")


def structure_key(tissue: TissueParams, weights: CostWeights, n_intervals: int,
                  options: TranscriptionOptions, model: TissueRecord | None = None) -> tuple:
    """What a built :class:`CollocationProblem` depends on: the model's name, n_internal and
    parameter count, K, the options and the weights (rho resolved on ``tissue``, Eq. 25), not the
    model's values (they are NLP parameters)."""
    rec = model_record(tissue, model)
    return (rec.model, rec.n_internal, rec.packed().size, int(n_intervals), options,
            replace(weights, control=weights.rho(tissue)))


_PROBLEMS: dict = {}
"""Built problems by :func:`structure_key`, least recently used first."""
_PROBLEMS_MAX = 4
"""Built structures kept. A sweep over the tissue (``graspsim mismatch``) meets a new structure in
every cell (rho of Eq. 25 follows the truth), ~17 MiB each at t_p = 1 s, h = 10 ms: unbounded, a
worker of the 9 x 9 map held 2.3 GiB. A run uses two (the warm and the cold options; ``mpc-robust``'s
scenarios share them, their values being parameters): four keep the current cell's and the last
one's; tasks run cell by cell, so an evicted structure is seldom asked for again."""
_BOUND: dict = {}
"""Their views bound to model values, by (structure, tissue, model): one object per belief, so that
caches keyed by the problem (:func:`graspsim.controllers.optimal.rti.rti_solver`) see the same one."""
_BOUND_MAX = 256


def _evict_problems() -> None:
    """Drop the least recently used structures (and their bound views) beyond :data:`_PROBLEMS_MAX`."""
    while len(_PROBLEMS) > _PROBLEMS_MAX:
        old = next(iter(_PROBLEMS))
        del _PROBLEMS[old]
        for vkey in [v for v in _BOUND if v[0] == old]:
            del _BOUND[vkey]


def problem(
    tissue: TissueParams, weights: CostWeights, n_intervals: int, options: TranscriptionOptions,
    model: TissueRecord | None = None,
) -> CollocationProblem:
    """A :class:`CollocationProblem` for the belief (``tissue``, ``model``): the NLP is built once per
    structure (:func:`structure_key`) and bound to these values (:meth:`CollocationProblem.bind`)."""
    key = structure_key(tissue, weights, n_intervals, options, model)
    vkey = (key, tissue, model)
    core = _PROBLEMS.pop(key, None)
    if core is not None:
        _PROBLEMS[key] = core  # the most recently used now
    bound = _BOUND.get(vkey)
    if bound is not None:
        return bound
    if core is None:
        core = _PROBLEMS[key] = CollocationProblem(tissue, weights, int(n_intervals), options, model=model)
        _evict_problems()
        bound = core
    else:
        bound = core if (core.tissue, core.model) == (tissue, model) else core.bind(tissue, model)
    if len(_BOUND) >= _BOUND_MAX:  # an adaptive controller binds many beliefs: forget the oldest
        _BOUND.pop(next(iter(_BOUND)))
    _BOUND[vkey] = bound
    return bound


def samples_per_interval(control_interval: float, sample_period: float) -> int:
    """h / dt as a whole number, or ConfigError: the plan must be applied by holding."""
    ratio = control_interval / sample_period
    n = round(ratio)
    if n < 1 or abs(ratio - n) > 1e-9 * max(1.0, ratio):
        raise ConfigError(
            "control_interval",
            control_interval,
            f"allowed: a whole multiple of the sample period {sample_period:g} s",
        )
    return n
