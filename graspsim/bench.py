"""``graspsim bench``: speed and memory figures measured in one run, each beside its baseline.

Machines are noisy: compare ratios measured in the same run, never absolute
times across runs. Every figure is the median of ``repeats`` timings after
one warm-up run (which pays numba's compile or cache load and any solver build).
"""

from __future__ import annotations

import dataclasses
import os
import platform
import subprocess
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path
from typing import Any, Callable

import numpy as np

from graspsim.controllers import make
from graspsim.errors import GraspsimError
from graspsim.experiments.outputs import versions
from graspsim.experiments.sweep import ControllerSpec, run_seeds
from graspsim.presets import Scenario
from graspsim.reference import ReferenceSpec
from graspsim.runner import run

QUICK_REFERENCE = ReferenceSpec(hold_start=0.5, hold_end=1.0, ramp_down_end=1.5, corner_width=0.1, t_final=2.0)
"""--quick: a 2-s grasp, a tenth of the paper's steps (checks the shape of the output only)."""

FEEDBACK = ("pid", "fldb")


class BenchFailed(GraspsimError, RuntimeError):
    """A run or command that the benchmark times failed: no figure is reported for a broken run."""

    def __init__(self, what: str, reason: str) -> None:
        self.what = what
        self.reason = reason
        super().__init__(f"bench: {what} failed: {reason}; no figures reported")


def _median_time(fn: Callable[[], Any], repeats: int, what: str = "a timed run") -> float:
    """Median seconds of ``repeats`` calls after one warm-up; a call that raises is :class:`BenchFailed`."""
    try:
        fn()  # warm-up: compile, cache load, solver build
        times = []
        for _ in range(repeats):
            t0 = time.perf_counter()
            fn()
            times.append(time.perf_counter() - t0)
    except BenchFailed:
        raise
    except Exception as exc:  # any failure of the timed code: name it, never time a broken run
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else ""
        raise BenchFailed(what, f"{type(exc).__name__}: {first}") from exc
    return float(np.median(times))


def _check_records(records, what: str) -> None:
    """Sweep records of a timed batch must all have finished (status ok)."""
    bad = [r for r in records if r.get("status") != "ok"]
    if bad:
        r = bad[0]
        raise BenchFailed(what, f"{len(bad)} of {len(records)} runs did not finish "
                                f"(seed {r.get('seed')}: {r.get('status')}: {r.get('message')})")


def machine() -> dict[str, Any]:
    info = {"cpu_count": os.cpu_count(), "platform": platform.platform(), "python": platform.python_version(),
            "processor": platform.processor() or platform.machine()}
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    info["cpu"] = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    return info


def controller_runs(scenario: Scenario, controllers, *, repeats: int, python_loop: bool = True) -> dict[str, dict]:
    """Seconds per run for each controller: ODE compiled, ODE plain Python, MuJoCo native and Python callback."""
    sc = scenario.with_noise(5.0, 5.0, seed=0)
    out: dict[str, dict] = {"ode_run_s": {}, "python_loop_run_s": {}, "mujoco_run_s": {},
                            "mujoco_python_callback_run_s": {}}
    for name in controllers:
        # the compiled ODE run takes tens of ms: more repeats for a steady median
        out["ode_run_s"][name] = _median_time(lambda: run(make(name), sc, backend="ode"), 4 * repeats,
                                              f"{name} on ode")
        out["mujoco_run_s"][name] = _median_time(lambda: run(make(name), sc, backend="mujoco"), repeats,
                                                 f"{name} on mujoco")
        out["mujoco_python_callback_run_s"][name] = _median_time(
            lambda: run(make(name), sc, backend="mujoco", plant_options={"tissue_callback": "python"}), 1,
            f"{name} on mujoco with the python callback")
        if python_loop:
            out["python_loop_run_s"][name] = _median_time(lambda: run(make(name), sc, backend="ode", fast=False), 1,
                                                          f"{name} on ode, plain loop")
    return out


def mujoco_step_floor(scenario: Scenario) -> float:
    """Seconds for one run's worth of bare ``mj_step`` calls (no callback, no controller), native.

    This is what MuJoCo's RK4 pipeline costs by itself (four full forward passes
    per step): no tissue-force path can make the MuJoCo backend faster than this.
    """
    import mujoco

    from graspsim.plants import callbacks
    from graspsim.plants.mujoco import load_model
    from graspsim.fastloop import mujoco_segment
    from graspsim.plants.native import mj_step_address
    from graspsim.controllers import laws

    if callbacks.installed() is not None:
        return float("nan")
    model = load_model(scenario)
    data = mujoco.MjData(model)
    n = scenario.n_samples
    z = np.zeros(n)
    table = np.zeros((n, 1))
    # the plant tuple of MujocoPlant.compiled_step on the exponential tissue (no carrier states)
    plant = (mj_step_address(), model._address, data._address, data.ctrl, data.qpos, data.qvel,
             data.actuator_force, 1, data.act, 0)
    seg = mujoco_segment()

    def go():
        mujoco.mj_resetData(model, data)
        x = np.zeros(2)
        seg(laws.TABLE, z[:1], z[:1], table, 0, n, x, z, z, z, True, 1.0, plant,
            np.zeros((n + 1, 2)), np.zeros((n, 2)), np.zeros(n), np.zeros(n))

    return _median_time(go, 3, "bare mj_step floor")


def tissue_runs(scenario: Scenario, *, repeats: int, controller: str = "fldb") -> dict[str, Any]:
    """Seconds per compiled closed-loop run on the 4-state ``qlv`` plant beside the exponential's.

    Issue 9 Sec. 7: the 20-s, 0.1-ms run on qlv within 2x the exponential's compiled run,
    on both backends (the controller's belief is the exponential in both).
    """
    from graspsim import tissues

    base = scenario.with_noise(5.0, 5.0, seed=0)
    qlv = replace(base, plant_tissue=tissues.make("qlv", alpha=base.tissue.alpha, beta=base.tissue.beta))
    times = {"exponential": {}, "qlv": {}}
    for label, sc in (("exponential", base), ("qlv", qlv)):
        for backend in ("ode", "mujoco"):
            times[label][backend] = _median_time(lambda: run(make(controller), sc, backend=backend, fast=True), repeats)
    return {
        "tissue_run_s": {**times, "controller": controller},
        "qlv_over_exponential": {b: times["qlv"][b] / times["exponential"][b] for b in ("ode", "mujoco")},
    }


def adaptive_runs(scenario: Scenario, *, repeats: int) -> dict[str, Any]:
    """Seconds per compiled 20-s, 0.1-ms ``fldb-adaptive`` run with the joint EKF (issue 10 Sec. 6: <= 0.1 s).

    At 5 %/5 % noise on the liver, the model at alpha 25 N against a truth of 60 N (the filter
    learns throughout); beside it the plain ``fldb``'s compiled run on the same scenario, and the
    grid RLS's for comparison.
    """
    sc = replace(scenario.with_noise(5.0, 5.0, seed=0), tissue=replace(scenario.tissue, alpha=60.0),
                 model=replace(scenario.tissue, alpha=25.0))
    out = {}
    for label, name, opts in (("ekf", "fldb-adaptive", {"estimator": "ekf"}), ("rls", "fldb-adaptive", {"estimator": "rls"}),
                              ("fldb", "fldb", {})):
        out[label] = _median_time(lambda: run(make(name, **opts), sc, backend="ode", fast=True), 4 * repeats,
                                  f"{name} {label} on ode")
    return {"adaptive_fldb_run_s": out, "adaptive_fldb_ekf_over_fldb": out["ekf"] / out["fldb"]}


def mpc_learning_solves(scenario: Scenario, *, adaptive_horizon: float = 0.01, robust_horizon: float = 0.1,
                        robust_reference: ReferenceSpec | None = None) -> dict[str, Any]:
    """Per-solve times of ``mpc-adaptive`` and of ``mpc-robust`` (9 scenarios) (issue 10 Sec. 6: <= 3 ms, <= 20 ms).

    Both at 5 %/5 % noise, the model at alpha 25 N against a truth of 60 N. ``mpc-adaptive``
    re-plans every ``adaptive_horizon`` on the joint EKF's estimate (median of the warm NLP solves;
    ``per_replan_ms``: the whole re-plan, binding the new model, its reference window and
    feedforward included, mean over the run). ``mpc-robust`` (3 x 3 factors 0.5..2 of the model's
    alpha, beta; Newton SQP on the tree, and IPOPT on the stacked NLP for comparison) re-plans every
    ``robust_horizon`` over the reference ``robust_reference`` (None: the scenario's; the solve's
    size is the horizon's, not the run's); a warm solve's time is the whole re-plan's solve call.
    ``mpc-robust-adaptive`` likewise, its tree re-centred on the joint EKF's estimate at each re-plan
    (``per_replan_ms``: the re-plan with the re-binding of the nine scenarios, mean over the run).
    """
    sc = replace(scenario.with_noise(5.0, 5.0, seed=0), tissue=replace(scenario.tissue, alpha=60.0),
                 model=replace(scenario.tissue, alpha=25.0))
    out: dict[str, Any] = {}
    ad = make("mpc-adaptive", applied_horizon=adaptive_horizon)
    t0 = time.perf_counter()
    try:
        run(ad, sc, backend="ode")
    except Exception as exc:
        raise BenchFailed("mpc-adaptive", f"{type(exc).__name__}: {exc}") from exc
    wall = time.perf_counter() - t0
    walls = np.array([s["wall_time"] for s in ad.solves if s.get("warm")]) * 1e3
    out["mpc_adaptive_solve_ms"] = {
        "median": float(np.median(walls)) if walls.size else float("nan"),
        "p99": float(np.percentile(walls, 99)) if walls.size else float("nan"),
        "per_replan_ms": 1e3 * wall / max(1, len(ad.solves)), "n_solves": len(ad.solves),
        "applied_horizon_s": adaptive_horizon, "run_wall_s": wall}
    rsc = sc if robust_reference is None else replace(sc, reference_spec=robust_reference)
    for key, name, tree_solver in (("mpc_robust_solve_ms", "mpc-robust", "sqp"),
                                   ("mpc_robust_ipopt_solve_ms", "mpc-robust", "ipopt"),
                                   ("mpc_robust_adaptive_solve_ms", "mpc-robust-adaptive", "sqp")):
        rb = make(name, applied_horizon=robust_horizon, tree_solver=tree_solver)
        rb.reset(rsc.for_controllers())  # builds the stacked NLPs outside the timed run
        t0 = time.perf_counter()
        try:
            run(rb, rsc, backend="ode")
        except Exception as exc:
            raise BenchFailed(name, f"{type(exc).__name__}: {exc}") from exc
        warm = [s for s in rb.solves if s.get("warm")]
        walls = np.array([s["wall_time"] for s in warm]) * 1e3
        out[key] = {
            "median": float(np.median(walls)) if walls.size else float("nan"),
            "p99": float(np.percentile(walls, 99)) if walls.size else float("nan"),
            "iterations_median": float(np.median([s["iterations"] for s in warm])) if warm else float("nan"),
            "n_solves": len(rb.solves), "scenarios": len(rb.grid), "applied_horizon_s": robust_horizon,
            "t_final_s": rsc.reference_spec.t_final, "run_wall_s": time.perf_counter() - t0,
            "solver": tree_solver, "sqp_solves": rb.info()["sqp_solves"],
            "per_replan_ms": 1e3 * (time.perf_counter() - t0) / max(1, len(rb.solves))}
    return out


def batch_rates(scenario: Scenario, *, n_seeds: int, workers=(1, 2)) -> dict[str, Any]:
    """Runs per second of PID and FLDB over ``n_seeds`` noise realisations, per worker count."""
    sc = scenario.with_noise(5.0, 5.0)
    rates = {}
    for w in workers:
        def batch():
            for name in FEEDBACK:
                _check_records(run_seeds(ControllerSpec.of(name), sc, range(n_seeds), workers=w),
                               f"batch of {name} on {w} worker(s)")
        seconds = _median_time(batch, 1, f"batch on {w} worker(s)")
        rates[str(w)] = len(FEEDBACK) * n_seeds / seconds
    eff = rates[str(workers[-1])] / (workers[-1] * rates[str(workers[0])]) if len(workers) > 1 else 1.0
    return {"batch_runs_per_s": rates, "batch_scaling_efficiency": eff, "batch_seeds": n_seeds}


def _checked(mpc, solves, every: int) -> list[int]:
    """About every ``every``-th of the solve indices ``solves`` whose plan the MPC kept (``plan_index``)."""
    wanted = set(solves)
    kept = [i for i in mpc.plan_index if i in wanted]
    stride = max(1, round(len(kept) * max(1, every) / max(1, len(wanted))))
    return kept[::stride]


def mpc_solves(scenario: Scenario, *, applied_horizon: float = 0.01, cold_every: int = 10) -> dict[str, Any]:
    """MPC (t_p = 1 s) re-planning every ``applied_horizon``: per-solve times, warm and cold, and the run's wall time.

    The warm figures are the run's own solves (MPC's default solver, warm-started). The cold
    baseline re-solves every ``cold_every``-th recorded problem (same x0, reference window and
    terminal data) with IPOPT from the reference guess (:meth:`graspsim.controllers.mpc.MPC.resolve`);
    ``cost_rel_diff`` is the largest |J_warm - J_ipopt| / |J_ipopt| over them and
    ``plan_max_abs_diff_N`` the largest difference of their planned forces.
    """
    sc = scenario.with_noise(5.0, 5.0, seed=0)
    warm = make("mpc", applied_horizon=applied_horizon)
    warm.reset(sc)  # builds (and caches) the solvers outside the timed run, as a real-time loop would
    t0 = time.perf_counter()
    try:
        run(warm, sc, backend="ode")
    except Exception as exc:
        raise BenchFailed(f"mpc with applied_horizon={applied_horizon:g} s", f"{type(exc).__name__}: {exc}") from exc
    wall = time.perf_counter() - t0
    walls = np.array([s["wall_time"] for s in warm.solves if s.get("warm")]) * 1e3
    picked = _checked(warm, range(len(warm.solves)), cold_every)
    cold_walls, rel, du = [], [], []
    for i in picked:
        ref = warm.resolve(i, solver="ipopt")
        cold_walls.append(ref.stats["wall_time"])
        rel.append(abs(warm.solves[i]["objective"] - ref.objective) / max(abs(ref.objective), 1e-300))
        du.append(float(np.max(np.abs(warm.plan(i) - ref.u))))
    return {
        "mpc_solve_ms": {
            "median": float(np.median(walls)) if walls.size else float("nan"),
            "p99": float(np.percentile(walls, 99)) if walls.size else float("nan"),
            "cold_ipopt_median": float(np.median(cold_walls)) * 1e3 if cold_walls else float("nan"),
            "cost_rel_diff": float(np.max(rel)) if rel else float("nan"),
            "plan_max_abs_diff_N": float(np.max(du)) if du else float("nan"),
            "n_solves": len(warm.solves),
            "n_cold": len(cold_walls),
            "solver": warm.transcription.solver,
        },
        "mpc_10ms_run_wall_s": wall,
        "mpc_applied_horizon_s": applied_horizon,
    }


def mpc_rti_solves(scenario: Scenario, *, applied_horizon: float = 0.001, check_every: int = 100,
                   n_variant_steps: int = 200) -> dict[str, Any]:
    """RTI MPC (``mpc_rti``: t_p = 1 s, one condensed QP per re-plan) re-planning every ``applied_horizon``
    over the whole run at 5 %/5 % noise: per-solve times and the run's wall time (issue 11 §2).

    ``mpc_rti_solve_ms`` are the run's RTI steps (the first, converged plan excluded): the
    whole step (``median``, ``p99``), its preparation (linearisation, condensing, the Riccati
    backward pass) and its feedback phase alone (the QP once x0 is known; the preparation can
    run before the sample arrives), and within the feedback the QP solver's call alone
    (``qp_call``: the Riccati forward pass and recovery, or HPIPM with a bound); ``cpu_*`` the
    step's thread CPU time (what is left of the wall time when other processes share the cores). ``cost_rel_diff`` and
    ``plan_max_abs_diff_N`` compare every ``check_every``-th step with the converged solve of
    the very same problem (fatrop from the reference guess, :meth:`MPC.resolve`): what one
    iteration leaves. ``mpc_1ms_run_wall_s`` is the wall time of the closed-loop run
    (targets: p99 <= 1 ms, run faster than real time), ``mpc_1ms_run["cpu_s"]`` its CPU time. ``n_fallbacks`` counts the re-plans
    whose QP failed and were solved to convergence instead (excluded from the step times).
    ``rti_qp_variants``: :func:`rti_qp_variants` on ``n_variant_steps`` of the run's re-plans.
    """
    sc = scenario.with_noise(5.0, 5.0, seed=0)
    c = make("mpc_rti", applied_horizon=applied_horizon)
    c.reset(sc)  # builds (and caches) the NLP, the cold solver and the RTI's QP outside the timed run
    t0, c0 = time.perf_counter(), time.process_time()
    r = run(c, sc, backend="ode")
    wall, run_cpu = time.perf_counter() - t0, time.process_time() - c0
    steps = [i for i, s in enumerate(c.solves) if "qp_iterations" in s]
    walls = np.array([c.solves[i]["wall_time"] for i in steps]) * 1e3
    fb = np.array([c.solves[i]["feedback_time"] for i in steps]) * 1e3
    prep = np.array([c.solves[i]["prepare_time"] for i in steps]) * 1e3
    qpit = np.array([c.solves[i]["qp_iterations"] for i in steps])
    qpt = np.array([c.solves[i].get("qp_time", np.nan) for i in steps]) * 1e3
    cpu = np.array([c.solves[i].get("cpu_time", np.nan) for i in steps]) * 1e3
    rel, du = [], []
    for i in _checked(c, steps, check_every):
        ref = c.resolve(i, solver="fatrop")
        rel.append(abs(c.solves[i]["objective"] - ref.objective) / max(abs(ref.objective), 1e-300))
        du.append(float(np.max(np.abs(c.plan(i) - ref.u))))

    def stat(a, f):
        return float(f(a)) if a.size else float("nan")

    t_final = scenario.reference_spec.t_final
    variants = rti_qp_variants(c, first=min(1000, len(c.solves) // 2), n_steps=n_variant_steps)
    return {
        **variants,
        "mpc_rti_solve_ms": {
            "median": stat(walls, np.median), "p99": stat(walls, lambda a: np.percentile(a, 99)),
            "feedback_median": stat(fb, np.median), "feedback_p99": stat(fb, lambda a: np.percentile(a, 99)),
            "prepare_median": stat(prep, np.median), "prepare_p99": stat(prep, lambda a: np.percentile(a, 99)),
            "qp_call_median": stat(qpt, np.median), "qp_call_p99": stat(qpt, lambda a: np.percentile(a, 99)),
            "cpu_median": stat(cpu, np.median), "cpu_p99": stat(cpu, lambda a: np.percentile(a, 99)),
            "qp_iterations_median": stat(qpit, np.median),
            "cost_rel_diff": float(np.max(rel)) if rel else float("nan"),
            "plan_max_abs_diff_N": float(np.max(du)) if du else float("nan"),
            "n_solves": len(c.solves), "n_rti_steps": len(steps), "n_checked": len(rel),
            "n_fallbacks": sum(1 for s in c.solves if s.get("fallback")),
            "qp_solver": c.rti_qp_solver, "qp_used": sorted({c.solves[i].get("qp", "?") for i in steps}),
            "hessian": c.rti_hessian,
            "prediction_horizon_s": c.prediction_horizon, "n_intervals": c.n_intervals,
            "applied_horizon_s": c.applied_horizon, "target_p99_ms": 1.0,
        },
        "mpc_1ms_run_wall_s": wall,
        "mpc_1ms_run": {"t_final_s": t_final, "real_time_factor": wall / t_final, "J": r.cost.total,
                        "cpu_s": run_cpu,  # the process's CPU time: what a loaded machine's wall time hides
                        "n_replans": len(c.solves), "target_wall_s": t_final},
    }


def rti_qp_variants(mpc, *, first: int = 1000, n_steps: int = 200) -> dict[str, Any]:
    """One RTI step solved by each QP variant on the same problems: where the step's time goes (issue 11 §2).

    ``mpc``: an ``mpc_rti`` controller after its run. The problems are its recorded re-plans
    ``first .. first + n_steps`` (x0, reference window, terminal data); each variant steps from
    the same start, the previous step of the default solver's chain (one converged solve
    before the first). Variants: the Riccati recursion on the condensed QP (the default), HPIPM
    on the condensed QP in each of its modes, and HPIPM on the uncondensed QP. Per variant [ms]:
    the step (median, p99), its preparation, the QP solver's call alone (``qp_call``: HPIPM
    alone is the floor of any HPIPM-based step) and the largest relative difference of the
    step's J from the default's (all solve the same QP: ~1e-10).
    """
    from graspsim.controllers.rti import HPIPM_MODES, RTISolver

    pr = mpc.collocation_problem
    idx = [i for i in range(first, min(first + n_steps + 1, len(mpc.solves)))]
    if len(idx) < 2:
        return {"rti_qp_variants": {"skipped": f"the run has {len(mpc.solves)} re-plans"}}
    args = [mpc.recorded_problem(i) for i in idx]
    starts = [mpc.resolve(idx[0], solver="fatrop").raw]
    default = RTISolver(pr)
    for a in args[1:-1]:
        a = dict(a)
        starts.append(default.solve(a.pop("x0"), a.pop("ref"), start=starts[-1], **a).raw)
    variants = {"riccati (condensed)": {}}
    variants.update({f"hpipm {m} (condensed)": {"qp_solver": "hpipm", "hpipm_mode": m} for m in HPIPM_MODES})
    variants["hpipm speed (uncondensed)"] = {"qp_solver": "hpipm", "condense": False, "hpipm_mode": "speed"}
    out, ref_J = {}, None
    for name, kw in variants.items():
        t_build = time.perf_counter()
        solver = RTISolver(pr, **kw)
        build = time.perf_counter() - t_build
        walls, cpus, preps, qps, its, Js = [], [], [], [], [], []
        for a, st in zip(args[1:], starts):
            a = dict(a)
            sol = solver.solve(a.pop("x0"), a.pop("ref"), start=st, **a)
            s = sol.stats
            walls.append(s["wall_time"])
            cpus.append(s["cpu_time"])
            preps.append(s["prepare_time"])
            qps.append(s["qp_time"])
            its.append(s["qp_iterations"])
            Js.append(sol.objective)
        Js = np.array(Js)
        ref_J = Js if ref_J is None else ref_J
        ms = lambda v, q: float(np.percentile(np.asarray(v) * 1e3, q))
        out[name] = {"median": ms(walls, 50), "p99": ms(walls, 99), "cpu_median": ms(cpus, 50),
                     "cpu_p99": ms(cpus, 99), "prepare_median": ms(preps, 50),
                     "qp_call_median": ms(qps, 50), "qp_call_p99": ms(qps, 99),
                     "qp_iterations_median": float(np.median(its)),
                     "J_rel_diff_max": float(np.max(np.abs(Js - ref_J) / np.abs(ref_J))), "build_s": build}
    return {"rti_qp_variants": {**out, "n_steps": len(args) - 1, "first": idx[0]}}


def do_mpc_comparison(scenario: Scenario, *, n_problems: int = 100) -> dict[str, Any]:
    """The same MPC problems solved by our collocation (fatrop) and by do-mpc (IPOPT), side by side.

    The problems: ``n_problems`` consecutive 10-ms re-plans of the noise-free closed loop from
    t = 0 (t_p = 1 s, 100 intervals, Radau 3; x0 of each is the previous plan one interval on),
    each solver warm-started from its own previous solution. Reports both solve times and
    both optimal costs (J / rho over the horizon), which must agree to 1e-6 relative
    (``costs_agree``). do-mpc is an optional extra: without it the key says so and nothing fails.
    """
    from graspsim import dompc
    from graspsim.controllers.transcription import problem

    if not dompc.available():
        return {"do_mpc": {"skipped": "do-mpc is not installed (pip install 'graspsim[compare]')"}}
    from importlib.metadata import version

    mpc = make("mpc")
    pr = problem(scenario.tissue, scenario.weights, mpc.n_intervals, mpc.transcription)
    cold = problem(scenario.tissue, scenario.weights, mpc.n_intervals,
                   dataclasses.replace(mpc.transcription, warm_start=False))
    t_build = time.perf_counter()
    other = dompc.DoMPCProblem(pr, scenario.reference)
    build = time.perf_counter() - t_build
    ours_ms, theirs_ms, rel, du, objs = [], [], [], [], []
    x0, prev = np.zeros(2), None
    for i in range(n_problems):
        t = i * pr.h
        ref = pr.reference_samples(scenario.reference, t)
        sol = (pr.solve(x0, ref, t0=t, start=pr.shift(prev, 1)) if prev is not None
               else cold.solve(x0, ref, t0=t))
        res = other.solve(x0, t)
        if i > 0:  # warm solves only, on both sides
            ours_ms.append(sol.stats["wall_time"] * 1e3)
            theirs_ms.append(res["make_step_wall"] * 1e3)
        f = sol.stats["objective_scaled"]
        rel.append(abs(res["objective_scaled"] - f) / abs(f))
        objs.append((f, res["objective_scaled"]))
        du.append(float(np.max(np.abs(res["u"] - sol.u))))
        prev, x0 = sol.raw, sol.x_mesh[1]
    return {"do_mpc": {
        "version": version("do-mpc"), "n_problems": n_problems,
        "graspsim_solve_ms_median": float(np.median(ours_ms)) if ours_ms else float("nan"),
        "graspsim_solver": mpc.transcription.solver,
        "do_mpc_solve_ms_median": float(np.median(theirs_ms)) if theirs_ms else float("nan"),
        "do_mpc_solver": "ipopt", "do_mpc_build_s": build,
        "cost_rel_diff_max": float(np.max(rel)), "plan_max_abs_diff_N": float(np.max(du)),
        "costs_agree": bool(np.max(rel) <= 1e-6),
        "first_objective": {"graspsim": objs[0][0], "do_mpc": objs[0][1]},
        "last_objective": {"graspsim": objs[-1][0], "do_mpc": objs[-1][1]},
    }}


MEMORY_SAMPLE_S = 0.2
"""Seconds between two readings of a command's memory (each costs ~3 ms of kernel time per 400 MiB)."""


def _process_memory(pid: int) -> tuple[float, float]:
    """(RSS, PSS) of one process in [MiB], from ``/proc/PID/smaps_rollup``.

    RSS counts every resident page the process maps, PSS divides each shared page by the
    number of processes mapping it. Without ``smaps_rollup`` (not Linux >= 4.14) PSS is
    reported equal to RSS (the upper figure).
    """
    import psutil

    try:
        with open(f"/proc/{pid}/smaps_rollup") as f:
            kb = {}
            for line in f:
                key, _, rest = line.partition(":")
                if key in ("Rss", "Pss"):
                    kb[key] = int(rest.split()[0])
        return kb["Rss"] / 1024, kb["Pss"] / 1024
    except (OSError, KeyError, ValueError):
        rss = psutil.Process(pid).memory_info().rss / 2**20
        return rss, rss


def tree_memory(pid: int) -> dict[str, Any]:
    """Resident memory of process ``pid`` and all its descendants now.

    ``rss_mib`` sums the processes' RSS: a page shared by several processes (the libraries
    that every worker maps: numpy, LLVM, CasADi) is counted once per process, so this is an
    upper figure (the one the bench has always reported). ``pss_mib`` sums PSS, which counts
    each shared page once in all (split among the processes mapping it): the memory the tree
    actually holds. ``processes`` gives each process's share (command line shortened).
    """
    import psutil

    try:
        root = psutil.Process(pid)
        procs = [root, *root.children(recursive=True)]
    except psutil.NoSuchProcess:
        return {"rss_mib": 0.0, "pss_mib": 0.0, "processes": []}
    rows = []
    for q in procs:
        try:
            rss, pss = _process_memory(q.pid)
            cmd = " ".join(q.cmdline())
        except (psutil.NoSuchProcess, psutil.AccessDenied):  # exited between listing and reading
            continue
        role = "command" if q.pid == pid else ("worker" if "multiprocessing" in cmd and "spawn_main" in cmd
                                                else "other")
        rows.append({"role": role, "rss_mib": round(rss, 1), "pss_mib": round(pss, 1), "cmd": cmd[-80:]})
    return {"rss_mib": sum(r["rss_mib"] for r in rows), "pss_mib": sum(r["pss_mib"] for r in rows),
            "processes": rows}


def measure_command(argv: list[str]) -> dict[str, Any]:
    """Wall time [s], exit code and peak resident memory of the whole process tree of ``graspsim argv``.

    The tree is read every :data:`MEMORY_SAMPLE_S`: ``peak_rss_mib`` is the largest sum of RSS,
    ``peak_pss_mib`` the largest sum of PSS (see :func:`tree_memory`), ``at_peak`` the processes
    at the RSS peak. ``cpu_s`` is the CPU time (user + system) of the whole tree (the command and
    the workers it waited for), ``load_average`` the machine's 1-min load at the start and the end:
    on a shared machine the wall time is an upper bound and the CPU time the steadier figure.

    Raises:
        BenchFailed: the command exited non-zero (its last line of stderr is in the message).
    """
    import resource

    load0 = os.getloadavg()[0]
    ru0 = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    with tempfile.TemporaryFile(mode="w+") as err:  # a file, not a pipe: a chatty child never blocks
        proc = subprocess.Popen([sys.executable, "-m", "graspsim", *argv], stdout=subprocess.DEVNULL, stderr=err)
        peak = {"rss_mib": 0.0, "pss_mib": 0.0, "processes": []}
        peak_pss = 0.0
        while proc.poll() is None:
            now = tree_memory(proc.pid)
            if now["rss_mib"] > peak["rss_mib"]:
                peak = now
            peak_pss = max(peak_pss, now["pss_mib"])
            time.sleep(MEMORY_SAMPLE_S)
        wall = time.perf_counter() - t0
        if proc.returncode != 0:
            err.seek(0)
            lines = [ln for ln in err.read().splitlines() if ln.strip()]
            raise BenchFailed(f"`graspsim {argv[0]}`",
                              f"exit code {proc.returncode}" + (f": {lines[-1].strip()}" if lines else ""))
    ru1 = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (ru1.ru_utime - ru0.ru_utime) + (ru1.ru_stime - ru0.ru_stime)
    return {"wall_s": wall, "cpu_s": cpu, "exit": proc.returncode, "peak_rss_mib": peak["rss_mib"],
            "peak_pss_mib": peak_pss, "at_peak": peak["processes"],
            "load_average": [load0, os.getloadavg()[0]]}


def command_cost(argv: list[str]) -> tuple[float, float, int]:
    """Wall time [s], peak resident memory of the whole process tree [MiB] (sum of RSS) and exit code
    of ``graspsim argv`` (:func:`measure_command`; raises :class:`BenchFailed` if it fails)."""
    m = measure_command(argv)
    return m["wall_s"], m["peak_rss_mib"], m["exit"]


def bench(*, quick: bool = False, skip_commands: bool = False) -> dict[str, Any]:
    """Every figure of the benchmark, one JSON-ready dict."""
    scenario = Scenario(reference_spec=QUICK_REFERENCE) if quick else Scenario()
    names = ["feedforward", "pid", "fldb", "olopt", "mpc"]
    repeats = 1 if quick else 5
    out: dict[str, Any] = {"quick": quick, "t_final_s": scenario.reference_spec.t_final,
                           "sample_period_s": scenario.conventions.sample_period}
    out.update(controller_runs(scenario, names, repeats=repeats))
    out["python_over_compiled"] = {
        k: out["python_loop_run_s"][k] / out["ode_run_s"][k] for k in out["python_loop_run_s"]}
    out["mujoco_over_ode"] = {k: out["mujoco_run_s"][k] / out["ode_run_s"][k] for k in out["ode_run_s"]}
    out["mujoco_step_floor_run_s"] = mujoco_step_floor(scenario)
    out["python_callback_over_native"] = {
        k: out["mujoco_python_callback_run_s"][k] / out["mujoco_run_s"][k] for k in out["mujoco_run_s"]}
    out.update(tissue_runs(scenario, repeats=repeats))
    out.update(adaptive_runs(scenario, repeats=repeats))
    out.update(batch_rates(scenario, n_seeds=4 if quick else 20))
    out.update(mpc_solves(scenario, applied_horizon=0.1 if quick else 0.01))
    out.update(mpc_rti_solves(scenario, check_every=20 if quick else 100, n_variant_steps=20 if quick else 200))
    out.update(mpc_learning_solves(scenario, adaptive_horizon=0.1 if quick else 0.01,
                                   robust_reference=QUICK_REFERENCE))
    out.update(do_mpc_comparison(scenario, n_problems=5 if quick else 100))
    if skip_commands:
        out.update({f"{name}_{what}": None for name in COMMANDS
                    for what in ("wall_s", "cpu_s", "peak_mib", "peak_pss_mib")})
    else:
        with tempfile.TemporaryDirectory() as tmp:
            if quick:
                rep = ["reproduce", "--seeds", "1", "--t-final", "12", "--out", str(Path(tmp) / "rep")]
                mp = ["map", "--input-noise", "0:5:2", "--output-noise", "0:5:2", "--seeds", "2",
                      "--controllers", "feedforward,fldb", "--t-final", "12", "--out", str(Path(tmp) / "map")]
                mm = ["mismatch", "--alpha-scale", "0.5:2:2", "--beta-scale", "1", "--seeds", "2",
                      "--controllers", "pid,fldb", "--t-final", "12", "--out", str(Path(tmp) / "mismatch")]
            else:
                rep = ["reproduce", "--out", str(Path(tmp) / "rep")]
                mp = ["map", "--input-noise", "0:10:11", "--output-noise", "0:10:11", "--seeds", "10",
                      "--out", str(Path(tmp) / "map")]
                # issue 9 Sec. 7: 9 x 9 x 4 controllers x 10 seeds, <= 10 min on 2 cores, < 1 GiB
                mm = ["mismatch", "--alpha-scale", "0.33:3:9", "--beta-scale", "0.33:3:9", "--seeds", "10",
                      "--controllers", "pid,fldb,olopt,mpc", "--out", str(Path(tmp) / "mismatch")]
            for name, argv in zip(COMMANDS, (rep, mp, mm)):
                m = measure_command(argv)
                # *_peak_mib: the sum of RSS, as always (shared pages once per process: the upper
                # figure); *_peak_pss_mib: each shared page counted once (see tree_memory)
                out.update({f"{name}_wall_s": m["wall_s"], f"{name}_cpu_s": m["cpu_s"],
                            f"{name}_peak_mib": m["peak_rss_mib"],
                            f"{name}_peak_pss_mib": m["peak_pss_mib"], f"{name}_exit": m["exit"],
                            f"{name}_memory_at_peak": m["at_peak"], f"{name}_load_average": m["load_average"]})
    out["machine"] = machine()
    out["versions"] = versions()  # the same record as every sweep's results.json
    return out


COMMANDS = ("reproduce", "map", "mismatch")
"""The commands the benchmark times as subprocesses (``*_wall_s``, ``*_cpu_s``, ``*_peak_mib``...)."""

REQUIRED_KEYS = ("ode_run_s", "python_loop_run_s", "mujoco_run_s", "mujoco_python_callback_run_s",
                 "batch_runs_per_s", "mpc_solve_ms", "mpc_10ms_run_wall_s",
                 "mpc_rti_solve_ms", "mpc_1ms_run_wall_s", "do_mpc", "reproduce_wall_s",
                 "reproduce_peak_mib", "map_wall_s", "map_peak_mib", "mismatch_wall_s", "mismatch_peak_mib",
                 "qlv_over_exponential", "machine", "versions")
"""Top-level keys of the benchmark's JSON (issue 5 §1)."""

