"""Milliseconds of MPC's solves: the nominal, RTI, adaptive and robust variants, and do-mpc beside them."""

from __future__ import annotations

import dataclasses
import time
from dataclasses import replace
from typing import Any

import numpy as np

from graspsim.bench.timing import BenchFailed
from graspsim.controllers import make
from graspsim.controllers.optimal.codegen import compiler
from graspsim.presets import Scenario
from graspsim.reference import ReferenceSpec
from graspsim.runner import run


def mpc_learning_solves(scenario: Scenario, *, adaptive_horizon: float = 0.01, robust_horizon: float = 0.1,
                        robust_reference: ReferenceSpec | None = None) -> dict[str, Any]:
    """Per-solve times of ``mpc-adaptive`` and of ``mpc-robust`` (9 scenarios) (targets <= 3 ms, <= 20 ms).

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

def _checked(mpc, solves, every: int) -> list[int]:
    """About every ``every``-th of the solve indices ``solves`` whose plan the MPC kept (``plan_index``)."""
    wanted = set(solves)
    kept = [i for i in mpc.plan_index if i in wanted]
    stride = max(1, round(len(kept) * max(1, every) / max(1, len(wanted))))
    return kept[::stride]

def mpc_solves(scenario: Scenario, *, applied_horizon: float = 0.01, cold_every: int = 10,
               codegen: str | None = None) -> dict[str, Any]:
    """MPC (t_p = 1 s) re-planning every ``applied_horizon``: per-solve times, warm and cold, and the run's wall time.

    The warm figures are the run's own solves (MPC's default solver, warm-started). The cold
    baseline re-solves every ``cold_every``-th recorded problem (same x0, reference window and
    terminal data) with IPOPT from the reference guess (:meth:`graspsim.controllers.mpc.nominal.MPC.resolve`);
    ``cost_rel_diff`` is the largest |J_warm - J_ipopt| / |J_ipopt| over them and
    ``plan_max_abs_diff_N`` the largest difference of their planned forces.

    ``codegen``: the NLP's functions as compiled C (``"c"``, MPC's ``codegen``) or in CasADi's
    virtual machine (``"off"``); None: ``"c"`` where there is a C compiler. With ``"c"`` the same run
    is timed in the virtual machine too (``mpc_solve_ms_vm``, ``mpc_10ms_run_wall_s_vm``), and
    ``codegen_same_J`` says whether the two runs' J are the same number.
    """
    if codegen is None:
        codegen = "c" if compiler() else "off"
    sc = scenario.with_noise(5.0, 5.0, seed=0)
    out = _mpc_solves(sc, applied_horizon, cold_every, codegen)
    if codegen == "c":
        vm = _mpc_solves(sc, applied_horizon, 0, "off")
        out["mpc_solve_ms_vm"] = {k: vm["mpc_solve_ms"][k] for k in ("median", "p99", "n_solves")}
        out["mpc_10ms_run_wall_s_vm"] = vm["mpc_10ms_run_wall_s"]
        out["codegen_same_J"] = vm["J"] == out["J"]
    del out["J"]
    return out


def _mpc_solves(sc: Scenario, applied_horizon: float, cold_every: int, codegen: str) -> dict[str, Any]:
    warm = make("mpc", applied_horizon=applied_horizon, codegen=codegen)
    warm.reset(sc)  # builds (and caches, compiles) the solvers outside the timed run, as a real-time loop would
    t0 = time.perf_counter()
    try:
        r = run(warm, sc, backend="ode")
    except Exception as exc:
        raise BenchFailed(f"mpc with applied_horizon={applied_horizon:g} s", f"{type(exc).__name__}: {exc}") from exc
    wall = time.perf_counter() - t0
    walls = np.array([s["wall_time"] for s in warm.solves if s.get("warm")]) * 1e3
    picked = _checked(warm, range(len(warm.solves)), cold_every) if cold_every else []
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
            "codegen": codegen,
        },
        "mpc_10ms_run_wall_s": wall,
        "mpc_applied_horizon_s": applied_horizon,
        "J": r.cost.total,
    }


def mpc_rti_solves(scenario: Scenario, *, applied_horizon: float = 0.001, check_every: int = 100,
                   n_variant_steps: int = 200, codegen: str | None = None) -> dict[str, Any]:
    """RTI MPC (``mpc_rti``: t_p = 1 s, one condensed QP per re-plan) re-planning every ``applied_horizon``
    over the whole run at 5 %/5 % noise: per-solve times and the run's wall time.

    ``codegen``: the step's functions as compiled C (``"c"``, MPC's ``codegen``) or in CasADi's
    virtual machine (``"off"``); None: ``"c"`` where there is a C compiler. The library is
    compiled (or loaded from the cache) in the controller's reset, outside the timed run.

    ``mpc_rti_solve_ms`` are the run's RTI steps (the first, converged plan excluded): the
    whole step (``median``, ``p99``), its preparation (linearisation, condensing, the Riccati
    backward pass) and its feedback phase alone (the QP once x0 is known; the preparation can
    run before the sample arrives), and within the feedback the QP solver's call alone
    (``qp_call``: the Riccati forward pass and recovery, or HPIPM with a bound). The controller
    reads no CPU clock in the run (a system call per phase); the step's thread CPU time (what is
    left of the wall time when other processes share the cores) is ``rti_qp_variants``'
    ``cpu_*`` of the same QP variant. ``cost_rel_diff`` and
    ``plan_max_abs_diff_N`` compare every ``check_every``-th step with the converged solve of
    the very same problem (fatrop from the reference guess, :meth:`MPC.resolve`): what one
    iteration leaves. ``mpc_1ms_run_wall_s`` is the wall time of the closed-loop run
    (targets: p99 <= 1 ms, run faster than real time), ``mpc_1ms_run["cpu_s"]`` its CPU time.
    ``n_fallbacks`` counts the re-plans whose QP failed and were solved to convergence instead
    (excluded from the step times).
    ``rti_qp_variants``: :func:`rti_qp_variants` on ``n_variant_steps`` of the run's re-plans.
    """
    sc = scenario.with_noise(5.0, 5.0, seed=0)
    if codegen is None:
        codegen = "c" if compiler() else "off"
    c = make("mpc_rti", applied_horizon=applied_horizon, codegen=codegen)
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
    rel, du = [], []
    for i in _checked(c, steps, check_every):
        ref = c.resolve(i, solver="fatrop")
        rel.append(abs(c.solves[i]["objective"] - ref.objective) / max(abs(ref.objective), 1e-300))
        du.append(float(np.max(np.abs(c.plan(i) - ref.u))))

    def stat(a, f):
        return float(f(a)) if a.size else float("nan")

    t_final = scenario.reference_spec.t_final
    variants = rti_qp_variants(c, first=min(1000, len(c.solves) // 2), n_steps=n_variant_steps,
                               compiled_c=codegen == "c")
    return {
        **variants,
        "mpc_rti_solve_ms": {
            "median": stat(walls, np.median), "p99": stat(walls, lambda a: np.percentile(a, 99)),
            "feedback_median": stat(fb, np.median), "feedback_p99": stat(fb, lambda a: np.percentile(a, 99)),
            "prepare_median": stat(prep, np.median), "prepare_p99": stat(prep, lambda a: np.percentile(a, 99)),
            "qp_call_median": stat(qpt, np.median), "qp_call_p99": stat(qpt, lambda a: np.percentile(a, 99)),
            "qp_iterations_median": stat(qpit, np.median),
            "cost_rel_diff": float(np.max(rel)) if rel else float("nan"),
            "plan_max_abs_diff_N": float(np.max(du)) if du else float("nan"),
            "n_solves": len(c.solves), "n_rti_steps": len(steps), "n_checked": len(rel),
            "n_fallbacks": sum(1 for s in c.solves if s.get("fallback")),
            "qp_solver": c.rti_qp_solver, "qp_used": sorted({c.solves[i].get("qp", "?") for i in steps}),
            "hessian": c.rti_hessian, "codegen": codegen,
            "prediction_horizon_s": c.prediction_horizon, "n_intervals": c.n_intervals,
            "applied_horizon_s": c.applied_horizon, "target_p99_ms": 1.0,
        },
        "mpc_1ms_run_wall_s": wall,
        "mpc_1ms_run": {"t_final_s": t_final, "real_time_factor": wall / t_final, "J": r.cost.total,
                        "cpu_s": run_cpu,  # the process's CPU time: what a loaded machine's wall time hides
                        "n_replans": len(c.solves), "target_wall_s": t_final},
    }

def rti_qp_variants(mpc, *, first: int = 1000, n_steps: int = 200, compiled_c: bool = False) -> dict[str, Any]:
    """One RTI step solved by each QP variant on the same problems: where the step's time goes.

    ``mpc``: an ``mpc_rti`` controller after its run. The problems are its recorded re-plans
    ``first .. first + n_steps`` (x0, reference window, terminal data); each variant steps from
    the same start, the previous step of the default solver's chain (one converged solve
    before the first). Variants: the Riccati recursion on the condensed QP (the default), HPIPM
    on the condensed QP in each of its modes, and HPIPM on the uncondensed QP, each in CasADi's
    virtual machine, and with ``compiled_c`` the default as compiled C too. Per variant [ms]:
    the step (median, p99), its preparation, the QP solver's call alone (``qp_call``: HPIPM
    alone is the floor of any HPIPM-based step) and the largest relative difference of the
    step's J from the default's (all solve the same QP: ~1e-10).
    """
    from graspsim.controllers.optimal.rti import HPIPM_MODES, RTISolver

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
    if compiled_c:
        variants["riccati (condensed, compiled C)"] = {"codegen": "c"}
    out, ref_J = {}, None
    for name, kw in variants.items():
        t_build = time.perf_counter()
        solver = RTISolver(pr, cpu_timing=True, **kw)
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

        def ms(v, q):
            return float(np.percentile(np.asarray(v) * 1e3, q))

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
    from graspsim.controllers.optimal.transcription import problem

    if not dompc.available():
        return {"do_mpc": {"skipped": "do-mpc is not installed (pip install 'graspsim[compare]')"}}
    from importlib.metadata import version

    mpc = make("mpc")
    # do-mpc's problem: one force per interval, held (its _u), optimised itself (no feedforward split)
    same = dataclasses.replace(mpc.transcription, control="hold", feedforward=False)
    pr = problem(scenario.tissue, scenario.weights, mpc.n_intervals, same)
    cold = problem(scenario.tissue, scenario.weights, mpc.n_intervals, dataclasses.replace(same, warm_start=False))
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
        du.append(float(np.max(np.abs(res["u"] - sol.control[:, 0]))))  # the held force per interval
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
