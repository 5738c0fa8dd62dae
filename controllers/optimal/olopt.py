"""Optimal open-loop control (OLOPT, Sec. IV-C, Eq. 12-23).

:class:`OptimalOpenLoop` solves min J over [0, t_f] with x(0) = x(t_f) = 0 (Eq. 18)
by the direct collocation of :mod:`graspsim.controllers.optimal.transcription` (input unconstrained
by default, as in the paper) and applies the solution as a table of one force per sample.
The plan is a correction on top of the feedforward of Eq. 1 along the reference,
u(t) = u_ff(t) + delta(t), with delta one value per collocation point (default) and
between them the interval's interpolant, taken at each sample's midpoint (``control``,
``feedforward``). delta = 0 is the feedforward controller's own table and a feasible point
of the NLP, so the optimum can only cost less; measured by the runner on the paper's liver
(0.1 ms): J = 5.985e-7 against the feedforward's 6.185e-7, the NLP's J within 1e-5 of the
continuous optimum (the indirect BVP below). The former plan, one force held per 10 ms
interval without the feedforward (``control="hold", feedforward=False``), cost 6.309e-7,
more than the feedforward: the held force's own error falls as h^2 (7.91e-7, 6.31e-7,
6.05e-7, 5.99e-7 at h = 20, 10, 5, 2 ms; ~h^2/12 rho int u_r'^2 dt = 2.9e-8 of its 3.2e-8
excess at 10 ms), and it reached 17x the feedforward's J on other tissues and ramps (315x on
a lightly damped one, whose resonance the held steps ring).

Any believed tissue model (``Scenario.model_tissue``): the plan is on its n-state model,
from rest (x1 = x2 = 0 and the internal states relaxed) to the jaw at rest at t_f (the
internal states free), on top of the model's own feedforward (z_r and u_ff of
:func:`graspsim.controllers.feedback.feedforward.feedforward`).

Solutions are cached by their inputs (in memory, and optionally as ``.npz`` files in
``cache_dir``), so a sweep never solves the same problem twice.

Its optimality is checked against Pontryagin's conditions by the oracles of
:mod:`graspsim.verification` (the costates of the NLP's multipliers against Eq. 23, and the
indirect method's two-point BVP).
"""

from __future__ import annotations

import hashlib
import json
import os
from dataclasses import asdict

import numpy as np

from graspsim import heap
from graspsim.controllers.core import laws
from graspsim.controllers.core.base import CompiledLaw, Controller, register
from graspsim.controllers.core.lawparams import TableParams
from graspsim.controllers.optimal.transcription import (
    CollocationProblem,
    CollocationSolution,
    TranscriptionOptions,
    check_model,
    feedforward_samples,
    problem,
    sample_plan,
    samples_per_interval,
)
from graspsim.errors import ConfigError, require_positive

_CACHE: dict[str, dict] = {}


def _key(scenario, options: TranscriptionOptions, input_limit) -> str:
    spec = {  # what the plan depends on: the belief and the task, never the truth itself
        "tissue": asdict(scenario.belief),
        "weights": asdict(scenario.task_weights),
        "reference": asdict(scenario.reference_spec),
        "hold_position": scenario.reference.hold_position,
        "transcription": asdict(options),
        "input_limit": input_limit,
    }
    if scenario.model_tissue is not None:  # another law than the exponential of "tissue" (key unchanged without)
        spec["model_tissue"] = scenario.model_tissue.to_dict()
    return hashlib.sha256(json.dumps(spec, sort_keys=True).encode()).hexdigest()[:24]


def solve_open_loop(
    scenario,
    *,
    options: TranscriptionOptions = TranscriptionOptions(terminal="fixed"),
    input_limit: float | None = None,
    keep_problem: bool = True,
) -> CollocationSolution:
    """The collocation solution of Eq. 12 over [0, t_f] with x(0) = x(t_f) = 0 (uncached).

    ``keep_problem``: keep the built NLP in the structure cache (:func:`transcription.problem`)
    for the next solve of the same structure. False builds it for this solve only: over the
    paper's 2000 intervals the built problem holds about 140 MiB, and a controller that caches
    its solution never solves the same problem again.
    """
    t_final = scenario.reference_spec.t_final
    K = samples_per_interval(t_final, options.control_interval)  # t_f / h whole
    model = scenario.model_tissue  # the belief's law (None: the exponential of scenario.belief)
    if keep_problem:  # the model, the task's weights
        pr = problem(scenario.belief, scenario.task_weights, K, options, model)
    else:
        pr = CollocationProblem(scenario.belief, scenario.task_weights, K, options, model=model)
    ref = pr.reference_samples(scenario.belief_reference, 0.0)  # the task's x_r, the model's u_r, u_ff, z_r
    # from rest (Sec. V: x(0) = 0, the tissue relaxed) back to rest (Eq. 18, on the jaw's state)
    return pr.solve(pr.record.rest_state(), ref, x_final=(0.0, 0.0), input_limit=input_limit)


@register("olopt")
class OptimalOpenLoop(Controller):
    """Optimal open loop of Sec. IV-C applied as a table of one force per sample.

    Args:
        control_interval: h, the mesh interval in [s] (default 10 ms); it divides t_f.
        control: ``"collocation"`` (default: one value per collocation point, interpolated to
            each sample) or ``"hold"`` (one value per interval, held).
        feedforward: optimise delta in u = u_ff + delta (default) rather than u itself.
        degree, scheme: collocation (see :mod:`graspsim.controllers.optimal.transcription`).
        input_limit: |u| <= input_limit [N] at the collocation points of the optimisation (the
            table is clipped to it at every sample), or None (paper: unconstrained).
        tol, max_iter: IPOPT settings.
        cache_dir: directory for ``.npz`` solution files, or None for the in-memory cache only.
    """

    has_compiled = True

    def __init__(
        self,
        *,
        control_interval: float = 0.01,
        control: str = "collocation",
        feedforward: bool = True,
        degree: int = 3,
        scheme: str = "radau",
        input_limit: float | None = None,
        tol: float = 1e-10,
        max_iter: int = 500,
        cache_dir: str | None = None,
    ) -> None:
        self.transcription = TranscriptionOptions(
            control_interval=control_interval, control=control, feedforward=feedforward,
            degree=degree, scheme=scheme, terminal="fixed", tol=tol, max_iter=max_iter,
        )
        if input_limit is not None:
            require_positive("input_limit", input_limit)
        self.input_limit = input_limit
        self.cache_dir = cache_dir
        self._table = np.zeros((0, 1))
        self._stats: dict = {}
        self.solution: dict | None = None

    def check(self, scenario) -> None:
        check_model(scenario.belief, scenario.model_tissue)
        samples_per_interval(self.transcription.control_interval, scenario.conventions.sample_period)
        samples_per_interval(scenario.reference_spec.t_final, self.transcription.control_interval)

    def reset(self, scenario) -> None:
        self.check(scenario)
        dt = scenario.conventions.sample_period
        per = samples_per_interval(self.transcription.control_interval, dt)
        key = _key(scenario, self.transcription, self.input_limit)
        entry = _CACHE.get(key)
        path = os.path.join(self.cache_dir, f"olopt-{key}.npz") if self.cache_dir else None
        cached = entry is not None
        if entry is None and path and os.path.exists(path):
            try:
                with np.load(path) as z:
                    entry = {k: z[k] for k in z.files}
                entry["stats"] = json.loads(str(entry.pop("stats_json")))
                cached = True
            except (OSError, ValueError, KeyError):  # unreadable: a miss, solved and written again
                entry = None
        if entry is None:
            sol = solve_open_loop(scenario, options=self.transcription, input_limit=self.input_limit,
                                  keep_problem=False)  # the solution is cached: the NLP is not needed again
            entry = {
                "u": sol.u, "control": sol.control, "t_mesh": sol.t_mesh, "x_mesh": sol.x_mesh,
                "objective": np.array(sol.objective), "stats": sol.stats,
            }
            if path:
                os.makedirs(self.cache_dir, exist_ok=True)
                tmp = f"{path}.{os.getpid()}.tmp.npz"  # written whole, then renamed into place
                np.savez(tmp, **{k: v for k, v in entry.items() if k != "stats"},
                         stats_json=json.dumps(sol.stats))
                os.replace(tmp, path)
            del sol
            heap.release()  # the freed NLP's pages back to the OS (not only to the C heap)
        _CACHE[key] = entry
        self.solution = entry
        self._stats = dict(entry["stats"], objective=float(entry["objective"]), cached=cached, key=key)
        n = scenario.n_samples
        delta = sample_plan(self.transcription, entry["control"], per)
        if delta.shape[0] != n:
            raise ConfigError("control_interval", self.transcription.control_interval,
                              "allowed: an interval that divides t_final")
        u = feedforward_samples(self.transcription, scenario.belief_reference, n, dt, scenario.model_tissue) + delta
        if self.input_limit is not None:  # the bound holds at the collocation points; keep it at every sample
            u = np.clip(u, -self.input_limit, self.input_limit)
        self._table = u[:, None].copy()

    def act(self, k, t, y) -> float:
        return laws.table_law(None, None, self._table[k], y[0], y[1])

    def compiled(self, k, t, y) -> CompiledLaw:
        return CompiledLaw(laws.TABLE, TableParams(), np.zeros(1), self._table, self._table.shape[0])

    def info(self) -> dict:
        return {
            "name": self.name,
            "transcription": asdict(self.transcription),
            "input_limit": self.input_limit,
            "solver": self._stats,
        }


def clear_cache() -> None:
    """Forget every in-memory open-loop solution."""
    _CACHE.clear()


def cached_solutions() -> dict[str, dict]:
    """The in-memory open-loop solutions by key, to hand to another process (:func:`add_solutions`)."""
    return dict(_CACHE)


def add_solutions(entries: dict[str, dict]) -> None:
    """Add solutions made elsewhere (:func:`cached_solutions` of another process) to this process's cache.

    A sweep solves each open-loop problem once and gives it to every worker, so no worker builds
    the NLP (see :func:`graspsim.experiments.sweep.execute`).
    """
    _CACHE.update(entries)
