"""``graspsim bench`` refuses to report figures of a run that failed: non-zero exit, one clear line."""

from __future__ import annotations

import json
import math
import os
from pathlib import Path

import pytest

from graspsim import bench
from graspsim.bench import TARGETS, over_floors, timings
from graspsim.bench import runs as bench_runs
from graspsim.cli import main
from graspsim.errors import SimulationDiverged

ROOT = Path(__file__).resolve().parents[1]


def test_bench_quick_fails_when_a_timed_run_fails(monkeypatch, capsys, tmp_path):
    """A failure injected into one sub-run (pid on MuJoCo) of ``bench --quick`` stops the bench.

    The runs before it are real; the failing one raises as a diverging run would. Exit 1, one
    line naming the sub-run and the error, no JSON printed, the --out folder never written.
    """
    real_run = bench_runs.run
    calls = []

    def failing_run(controller, scenario, **kw):
        calls.append((controller.name, kw.get("backend")))
        if controller.name == "pid" and kw.get("backend") == "mujoco":
            raise SimulationDiverged(0.25, (2.0, -3.0), "injected failure")
        return real_run(controller, scenario, **kw)

    monkeypatch.setattr(bench_runs, "run", failing_run)
    out = tmp_path / "bench"
    assert main(["bench", "--quick", "--skip-commands", "--out", str(out)]) == 1
    captured = capsys.readouterr()
    lines = [ln for ln in captured.err.splitlines() if ln.strip()]
    assert len(lines) == 1, captured.err
    assert "bench: pid on mujoco failed: SimulationDiverged: simulation diverged at t=0.25 s" in lines[0]
    assert "injected failure" in lines[0]
    assert captured.out == ""
    assert not out.exists()
    assert ("feedforward", "mujoco") in calls and calls[-1] == ("pid", "mujoco")  # stopped at the failure


def test_a_failing_timed_command_fails_the_bench():
    """`reproduce` and `map` are timed as subprocesses: a non-zero exit is a failure, with its message."""
    with pytest.raises(bench.BenchFailed) as exc:
        bench.command_cost(["run", "--controller", "nope"])
    msg = str(exc.value)
    assert "`graspsim run` failed: exit code 2" in msg and "--controller: got 'nope'" in msg


def test_a_batch_with_an_unfinished_run_fails_the_bench(monkeypatch, short):
    """Batch rates count only finished runs: one diverged seed fails the bench, naming it."""

    def one_diverged(spec, scenario, seeds, **kw):
        return [{"seed": s, "status": "diverged" if s == 2 else "ok", "message": "runaway" if s == 2 else ""}
                for s in seeds]

    monkeypatch.setattr(bench_runs, "run_seeds", one_diverged)
    with pytest.raises(bench.BenchFailed, match=r"batch of pid on 1 worker\(s\) failed: 1 of 4 runs did not finish "
                                                r"\(seed 2: diverged: runaway\)"):
        bench.batch_rates(short, n_seeds=4)


# --- Plausibility of the figures against bounds that do not come from the bench --------------

def _positive(x) -> bool:
    return isinstance(x, (int, float)) and math.isfinite(x) and x > 0


def bench_implausibilities(rep: dict, *, ram_mib: float) -> list[str]:
    """Every figure of a bench report that breaks a bound known without the bench: a run's step count
    is t_final / period (200 000 for the paper's 20 s at 0.1 ms); a time is > 0 and a part is shorter
    than its whole (one solve than its run; the median of n steps times n / 2 than the run, as at
    least half the steps last the median or more); a median <= its 99th percentile; a phase's
    median <= the step's median (each phase is part of each step); ratios are the quotients of their
    figures; memory is > 0 and below the machine's RAM, PSS <= RSS. Returns what fails ([] if none)."""
    bad: list[str] = []

    def need(cond: bool, what: str) -> None:
        if not cond:
            bad.append(what)

    t_final, period = rep["t_final_s"], rep["sample_period_s"]
    steps = t_final / period
    need(abs(steps - round(steps)) < 1e-6, f"t_final / period = {steps} is not a whole number of steps")
    if rep["quick"] is False:
        need(round(steps) == 200_000, f"a full bench run has {steps} steps, not 20 s / 0.1 ms = 200 000")
    floor_s = round(steps) * 1e-9  # no run is faster than a nanosecond a step
    for group in ("ode_run_s", "python_loop_run_s", "mujoco_run_s", "mujoco_python_callback_run_s"):
        for name, s in rep[group].items():
            need(_positive(s) and s > floor_s, f"{group}.{name} = {s} s is not above {floor_s} s")
    for ratio, (num, den) in {"python_over_compiled": ("python_loop_run_s", "ode_run_s"),
                              "mujoco_over_ode": ("mujoco_run_s", "ode_run_s"),
                              "python_callback_over_native": ("mujoco_python_callback_run_s", "mujoco_run_s")}.items():
        for name, r in rep.get(ratio, {}).items():
            if not rep[den][name] > 0:
                continue  # reported above
            want = rep[num][name] / rep[den][name]
            need(math.isclose(r, want, rel_tol=1e-12), f"{ratio}.{name} = {r}, its figures give {want}")
    need(_positive(rep["mujoco_step_floor_run_s"]), "mujoco_step_floor_run_s is not > 0")
    rates = rep["batch_runs_per_s"]
    need(all(_positive(v) for v in rates.values()), f"batch_runs_per_s {rates} not all > 0")
    if "1" in rates and "2" in rates:
        want = rates["2"] / (2 * rates["1"])
        need(math.isclose(rep["batch_scaling_efficiency"], want, rel_tol=1e-12),
             f"batch_scaling_efficiency {rep['batch_scaling_efficiency']} is not rate(2) / (2 rate(1)) = {want}")
    m = rep["mpc_solve_ms"]
    need(_positive(m["median"]) and m["median"] <= m["p99"], f"mpc_solve_ms median {m['median']} > p99 {m['p99']}")
    need(m["n_solves"] == round(t_final / rep["mpc_applied_horizon_s"]),
         f"mpc re-planned {m['n_solves']} times in {t_final} s every {rep['mpc_applied_horizon_s']} s")
    need(m["median"] * 1e-3 < rep["mpc_10ms_run_wall_s"], "an MPC solve outlasts its whole run")
    need(m["cost_rel_diff"] <= 1e-6, f"warm and cold MPC solves differ by {m['cost_rel_diff']} (solver tol 1e-10)")
    r = rep["mpc_rti_solve_ms"]
    need(_positive(r["median"]) and r["median"] <= r["p99"], f"mpc_rti_solve_ms median {r['median']} > p99 {r['p99']}")
    for phase in ("feedback", "prepare"):
        if f"{phase}_median" in r:
            need(r[f"{phase}_median"] <= r["median"] * (1 + 1e-9), f"RTI {phase} median exceeds the step's")
            if f"{phase}_p99" in r:  # not in older reports
                need(r[f"{phase}_median"] <= r[f"{phase}_p99"], f"RTI {phase} median > its p99")
    need(r["n_solves"] == round(t_final / r["applied_horizon_s"]),
         f"RTI re-planned {r['n_solves']} times in {t_final} s every {r['applied_horizon_s']} s")
    # every re-plan but the first (converged) is an RTI step, bar the fallbacks (solved to convergence)
    need(r["n_solves"] - 1 - r["n_fallbacks"] <= r["n_rti_steps"] <= r["n_solves"] - 1,
         f"{r['n_rti_steps']} RTI steps do not fit {r['n_solves']} re-plans with {r['n_fallbacks']} fallbacks")
    need(r["median"] * 1e-3 * r["n_rti_steps"] / 2 <= rep["mpc_1ms_run_wall_s"],
         f"half the RTI steps at the median ({r['median']} ms x {r['n_rti_steps']} / 2) outlast the run")
    run1 = rep["mpc_1ms_run"]
    need(run1["n_replans"] == r["n_solves"] and run1["t_final_s"] == t_final, "mpc_1ms_run is not the RTI run")
    need(math.isclose(run1["real_time_factor"], rep["mpc_1ms_run_wall_s"] / t_final, rel_tol=1e-12),
         "real_time_factor is not wall / t_final")
    need(_positive(run1["J"]), f"the RTI run's J = {run1['J']} is not > 0")
    for name in ("reproduce", "map", "mismatch"):
        wall, peak = rep.get(f"{name}_wall_s"), rep.get(f"{name}_peak_mib")
        if wall is None:  # not measured (--skip-commands) or not in an older report
            continue
        need(rep.get(f"{name}_exit", 0) == 0, f"{name} exited {rep.get(f'{name}_exit')}")
        need(_positive(wall), f"{name}_wall_s = {wall}")
        need(_positive(peak) and peak < ram_mib, f"{name}_peak_mib = {peak} is not in (0, {ram_mib:.0f}) MiB")
        pss = rep.get(f"{name}_peak_pss_mib")
        if pss is not None:
            need(0 < pss <= peak, f"{name} PSS {pss} MiB is not in (0, RSS = {peak}]")
        cpu = rep.get(f"{name}_cpu_s")
        if cpu is not None:  # the tree's CPU time fits in its wall time on every core (5 % for the sampling)
            need(0 < cpu <= wall * rep["machine"]["cpu_count"] * 1.05, f"{name}_cpu_s = {cpu} > wall x cores")
    if "over_floors" in rep:  # not in older reports
        of = rep["over_floors"]
        mj, rk4 = rep["mujoco_step_floor_run_s"], rep["ode_step_floor_run_s"]
        need(_positive(rk4) and rk4 < rep["ode_run_s"]["feedforward"] * 1.5,
             f"ode_step_floor_run_s = {rk4} is not in (0, the feedforward's compiled run x 1.5]")
        for path, r in of["ratios"].items():
            ok = (math.isclose(r["over_mj_step"], r["s"] / mj, rel_tol=1e-12)
                  and math.isclose(r["over_ode_rk4"], r["s"] / rk4, rel_tol=1e-12))
            need(ok, f"over_floors.{path} is not t / floor")
        for path, t in of["targets"].items():
            need(math.isclose(t["target"], TARGETS[path] * mj / of["reference_mj_step_s"], rel_tol=1e-12)
                 and t["met"] == (t["value"] <= t["target"]), f"over_floors target {path} is not scaled by the floor")
    return bad


def _ram_mib() -> float:
    import psutil

    return psutil.virtual_memory().total / 2**20


def test_the_committed_bench_report_is_plausible():
    """docs/bench.json, the full bench on 2 cores, within the bounds above."""
    rep = json.loads((ROOT / "docs" / "bench.json").read_text())
    assert rep["quick"] is False
    assert bench_implausibilities(rep, ram_mib=_ram_mib()) == []


@pytest.mark.skipif(not os.environ.get("GRASPSIM_BENCH_JSON"), reason="set GRASPSIM_BENCH_JSON to a bench report")
def test_a_fresh_bench_report_is_plausible():
    """The report that .ci/run's `graspsim bench --quick` just wrote (2 s at 0.1 ms: 20 000 steps)."""
    rep = json.loads(Path(os.environ["GRASPSIM_BENCH_JSON"]).read_text())
    assert round(rep["t_final_s"] / rep["sample_period_s"]) == (20_000 if rep["quick"] else 200_000)
    assert bench_implausibilities(rep, ram_mib=_ram_mib()) == []


@pytest.mark.parametrize("corrupt, expect", [
    (lambda r: r["mpc_rti_solve_ms"].update(median=r["mpc_rti_solve_ms"]["p99"] * 2), "median"),
    (lambda r: r.update(sample_period_s=1e-3), "200 000"),
    (lambda r: r["ode_run_s"].update(pid=0.0), "ode_run_s.pid"),
    (lambda r: r.update(reproduce_peak_mib=1e9), "reproduce_peak_mib"),
    (lambda r: r["mpc_solve_ms"].update(n_solves=r["mpc_solve_ms"]["n_solves"] - 1), "re-planned"),
    (lambda r: r["python_over_compiled"].update(mpc=1.0), "python_over_compiled.mpc"),
    (lambda r: r.update(mpc_1ms_run_wall_s=1e-3), "outlast the run"),
    (lambda r: r["mpc_rti_solve_ms"].update(n_rti_steps=r["mpc_rti_solve_ms"]["n_solves"]), "RTI steps"),
])
def test_the_bounds_catch_an_implausible_figure(corrupt, expect):
    rep = json.loads((ROOT / "docs" / "bench.json").read_text())
    corrupt(rep)
    bad = bench_implausibilities(rep, ram_mib=_ram_mib())
    assert any(expect in b for b in bad), bad


def test_a_measured_command_is_within_its_outer_wall_time_and_the_machine():
    """measure_command on a real 2-s run: its wall time lies within the caller's own, its CPU time
    within wall x cores, its peak memory in (0, RAM), PSS <= RSS."""
    import time

    t0 = time.perf_counter()
    m = bench.measure_command(["run", "--controller", "feedforward", "--t-final", "2", "--hold-start", "0.5",
                               "--hold-end", "1.0", "--ramp-down-end", "1.5", "--corner-width", "0.1",
                               "--sample-period", "1e-3", "--json"])
    outer = time.perf_counter() - t0
    assert m["exit"] == 0 and 0 < m["wall_s"] <= outer
    assert 0 < m["cpu_s"] <= m["wall_s"] * os.cpu_count() * 1.05
    assert 0 < m["peak_pss_mib"] <= m["peak_rss_mib"] < _ram_mib()


def test_timings_are_the_durations_of_a_report_in_seconds():
    """The figures that travel: every *_s / *_ms / *_us number (or dict of them) in seconds, but the
    grasp's settings and the floors; each over both floors; the targets scaled by the mj_step floor."""
    rep = {"t_final_s": 20.0, "sample_period_s": 1e-4, "mpc_applied_horizon_s": 0.01,
           "ode_run_s": {"pid": 0.02}, "mpc_solve_ms": {"median": 1.6, "p99": 3.0, "n_solves": 2000,
                                                      "cost_rel_diff": 1e-10, "prediction_horizon_s": 1.0,
                                                      "target_p99_ms": 1.0},
           "env_step_us": {"gym_make": 8.0}, "map_wall_s": 150.0, "batch_runs_per_s": {"1": 20.0},
           "mujoco_step_floor_run_s": 1.66, "ode_step_floor_run_s": 0.01}
    assert timings(rep) == {"ode_run_s.pid": 0.02, "mpc_solve_ms.median": 1.6e-3, "mpc_solve_ms.p99": 3.0e-3,
                            "env_step_us.gym_make": 8.0e-6, "map_wall_s": 150.0}
    of = over_floors(rep)
    assert of["ratios"]["map_wall_s"] == {"s": 150.0, "over_mj_step": 150.0 / 1.66, "over_ode_rk4": 150.0 / 0.01}
    # this machine's floor is twice the reference's: every target doubles
    assert of["targets"]["map_wall_s"] == {"value": 150.0, "target": pytest.approx(240.0, rel=1e-15), "met": True}
    assert of["targets"]["mpc_solve_ms.median"] == {"value": 1.6, "target": pytest.approx(3.0, rel=1e-15),
                                                    "met": True}
    assert "mpc_rti_solve_ms.p99" not in of["targets"]  # not in this report
