"""``graspsim bench``: speed and memory figures measured in one run, each beside its baseline.

One module per kind of figure: :mod:`~graspsim.bench.timing` (the clock and the machine),
:mod:`~graspsim.bench.runs` (whole runs), :mod:`~graspsim.bench.solves` (MPC's solves),
:mod:`~graspsim.bench.memory` (commands as subprocesses); :func:`bench` gathers them all.
"""

from __future__ import annotations

import tempfile
from pathlib import Path
from typing import Any

from graspsim.bench.memory import MEMORY_SAMPLE_S, command_cost, measure_command, tree_memory
from graspsim.bench.runs import (
    adaptive_runs,
    batch_rates,
    controller_runs,
    learning_runs,
    mujoco_step_floor,
    ode_step_floor,
    protocol_runs,
    tissue_runs,
)
from graspsim.bench.solves import do_mpc_comparison, mpc_learning_solves, mpc_rti_solves, mpc_solves, rti_qp_variants
from graspsim.bench.timing import FEEDBACK, QUICK_REFERENCE, TARGETS, BenchFailed, machine, over_floors, timings
from graspsim.experiments.outputs import versions
from graspsim.presets import Scenario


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
    out["ode_step_floor_run_s"] = ode_step_floor(scenario)
    out["python_callback_over_native"] = {
        k: out["mujoco_python_callback_run_s"][k] / out["mujoco_run_s"][k] for k in out["mujoco_run_s"]}
    out.update(tissue_runs(scenario, repeats=repeats))
    out.update(protocol_runs(scenario, repeats=repeats))
    out.update(learning_runs(scenario, repeats=repeats))
    out.update(adaptive_runs(scenario, repeats=repeats))
    out.update(batch_rates(scenario, n_seeds=4 if quick else 20))
    # the quick check runs the virtual machine: compiling the solvers' C (~20-40 s each) is for the figures
    out.update(mpc_solves(scenario, applied_horizon=0.1 if quick else 0.01, codegen="off" if quick else None))
    out.update(mpc_rti_solves(scenario, check_every=20 if quick else 100, n_variant_steps=20 if quick else 200,
                              codegen="off" if quick else None))
    out.update(mpc_learning_solves(scenario, adaptive_horizon=0.1 if quick else 0.01,
                                   robust_reference=QUICK_REFERENCE))
    out.update(do_mpc_comparison(scenario, n_problems=5 if quick else 100))
    if skip_commands:
        out.update({f"{name}_{what}": None for name in COMMANDS
                    for what in ("wall_s", "cpu_s", "peak_mib", "peak_pss_mib")})
    else:
        with tempfile.TemporaryDirectory() as tmp:
            if quick:
                # the check's reproduce in CasADi's virtual machine: compiling MPC's C is for the figures
                rep = ["reproduce", "--seeds", "1", "--t-final", "12", "--codegen", "off",
                       "--out", str(Path(tmp) / "rep")]
                mp = ["map", "--input-noise", "0:5:2", "--output-noise", "0:5:2", "--seeds", "2",
                      "--controllers", "feedforward,fldb", "--t-final", "12", "--out", str(Path(tmp) / "map")]
                mm = ["mismatch", "--alpha-scale", "0.5:2:2", "--beta-scale", "1", "--seeds", "2",
                      "--controllers", "pid,fldb", "--t-final", "12", "--out", str(Path(tmp) / "mismatch")]
            else:
                rep = ["reproduce", "--out", str(Path(tmp) / "rep")]
                mp = ["map", "--input-noise", "0:10:11", "--output-noise", "0:10:11", "--seeds", "10",
                      "--out", str(Path(tmp) / "map")]
                # 9 x 9 x 4 controllers x 10 seeds, <= 10 min on 2 cores, < 1 GiB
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
    out["over_floors"] = over_floors(out)  # every timing as a ratio to this machine's floors
    out["machine"] = machine()
    out["versions"] = versions()  # the same record as every sweep's results.json
    return out

COMMANDS = ("reproduce", "map", "mismatch")
"""The commands the benchmark times as subprocesses (``*_wall_s``, ``*_cpu_s``, ``*_peak_mib``...)."""

REQUIRED_KEYS = ("ode_run_s", "python_loop_run_s", "mujoco_run_s", "mujoco_python_callback_run_s",
                 "batch_runs_per_s", "mpc_solve_ms", "mpc_10ms_run_wall_s",
                 "mpc_rti_solve_ms", "mpc_1ms_run_wall_s", "do_mpc", "reproduce_wall_s",
                 "reproduce_peak_mib", "map_wall_s", "map_peak_mib", "mismatch_wall_s", "mismatch_peak_mib",
                 "qlv_over_exponential", "mujoco_step_floor_run_s", "ode_step_floor_run_s", "over_floors",
                 "machine", "versions")
"""Top-level keys of the benchmark's JSON."""


__all__ = [
    "COMMANDS", "FEEDBACK", "MEMORY_SAMPLE_S", "QUICK_REFERENCE", "REQUIRED_KEYS", "BenchFailed", "adaptive_runs",
    "batch_rates", "bench", "command_cost", "controller_runs", "learning_runs", "do_mpc_comparison", "machine",
    "measure_command",
    "mpc_learning_solves", "mpc_rti_solves", "mpc_solves", "mujoco_step_floor", "ode_step_floor", "over_floors",
    "protocol_runs", "rti_qp_variants", "TARGETS", "timings", "tissue_runs",
    "tree_memory",
]
