"""``graspsim reproduce``: the table and Figs. 2-6 of Sec. V from one command.

Defaults: the ODE backend (RK4 on Eq. 1 at the sample period; ``--backend
mujoco`` runs the same on MuJoCo, about 10x slower per run, and the backends'
cross-check keeps them to the same numbers), the paper preset, 10 seeds per
controller and condition, and a coarse 3 x 3 map (0, 5, 10 %) with 6 seeds for
Fig. 6; about a minute on 2 cores.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

from graspsim.commands.argtypes import natural, positive_int, values
from graspsim.commands.helptext import description, example
from graspsim.commands.map import summarize_map, write_map_figures
from graspsim.commands.outputs import atomic_dir, write_json
from graspsim.commands.scenario_options import add_scenario_options
from graspsim.commands.sweeping import (
    DEFAULT_CONTROLLERS,
    add_sweep_options,
    check_backend,
    check_size,
    controllers_from_args,
    failure_status,
    run_sweep,
    seed_range,
)
from graspsim.experiments.grammar import NOISE_LEVELS

EXAMPLE = "graspsim reproduce --seeds 10 --map-input-noise 0:10:3 --map-output-noise 0:10:3 --out out/reproduce"


def add_parser(sub):
    p = sub.add_parser("reproduce", help="the paper's table and Figs. 2-6 (Sec. V), beside its numbers",
                       description=description(__doc__), epilog=example(EXAMPLE))
    add_sweep_options(p, default_out="out/reproduce", default_seeds=10)
    p.add_argument("--map-input-noise", type=values(NOISE_LEVELS), default="0:10:3", metavar="LEVELS",
                   help="input noise levels of the Fig. 6 map: a,b,c or START:STOP:COUNT (default 0:10:3)")
    p.add_argument("--map-output-noise", type=values(NOISE_LEVELS), default="0:10:3", metavar="LEVELS",
                   help="output noise levels of the map (default 0:10:3)")
    p.add_argument("--map-seeds", type=natural, default=6, help="seeds per map cell; 0 skips the map (default 6)")
    p.add_argument("--trace-seed", type=natural, default=0, help="seed re-run for the trajectories of Figs. 3-5")
    p.add_argument("--rerun", type=Path, help="write a rerun recording (.rrd) of the trajectory runs")
    p.add_argument("--rerun-stride", type=positive_int, default=10,
                   help="log every N-th sample to the recording (default 10: 1 ms at the paper's period)")
    add_scenario_options(p)
    return p


def main(args) -> int:
    from graspsim.commands.scenario_options import scenario_from_args
    from graspsim.experiments import noisemap, reproduce, stats
    from graspsim.experiments.outputs import versions
    from graspsim.experiments.plan import SweepPlan
    from graspsim.experiments.store import write_csv
    from graspsim.viz import figures

    t_start = time.perf_counter()
    scenario = scenario_from_args(args)
    specs = controllers_from_args(args, DEFAULT_CONTROLLERS, scenario=scenario)
    backend = check_backend(args.backend)
    if args.rerun is not None and args.rerun.suffix != ".rrd":
        from graspsim.errors import ConfigError

        raise ConfigError("--rerun", str(args.rerun), "allowed: a file name ending in .rrd")
    inputs, outputs = args.map_input_noise, args.map_output_noise
    check_size(len(specs) * (len(reproduce.CONDITIONS) * args.seeds
                             + len(inputs) * len(outputs) * args.map_seeds), args)
    plan = SweepPlan(controllers=specs, scenario=scenario, cells=tuple(reproduce.CONDITIONS.values()),
                     seeds=seed_range(args), backend=backend, seeds_per_task=args.seeds_per_task)
    map_plan = None
    if args.map_seeds > 0:
        map_plan = SweepPlan(controllers=specs, scenario=scenario, cells=noisemap.cells_of(inputs, outputs),
                             seeds=tuple(range(args.map_seeds)), backend=backend,
                             seeds_per_task=args.seeds_per_task)
    config = {"command": "reproduce", "table": plan.config(),
              "map": map_plan.config() if map_plan else None, "trace_seed": args.trace_seed}
    report, tables = run_sweep(args, [plan] + ([map_plan] if map_plan else []), config, "reproduce")
    rows, map_rows = tables[0], (tables[1] if map_plan else [])

    names = [s.label for s in specs]
    summary = reproduce.summarize(rows, names)
    text = reproduce.format_table(summary, names, len(plan.seeds))
    map_result = summarize_map(map_rows, names, inputs, outputs) if map_plan else None

    print("re-running one seed per controller and condition for Figs. 3-5"
          + (" and the recording" if args.rerun else ""), file=sys.stderr)
    recorder = None
    if args.rerun is not None:
        from graspsim.viz import recording

        recorder = recording.Recorder(args.rerun)
    try:
        on_rollout = (lambda c, n, r: recorder.log_rollout(c, n, r, stride=args.rerun_stride)) if recorder else None
        tr = reproduce.traces(specs, scenario, backend=backend, seed=args.trace_seed, on_rollout=on_rollout)
    finally:
        if recorder is not None:
            recorder.close()

    with atomic_dir(args.out) as tmp:
        write_csv(tmp / "results.csv", rows)
        if map_plan:
            write_csv(tmp / "map_results.csv", map_rows)
        (tmp / "table.txt").write_text(text)
        write_json(tmp / "results.json", {
            "command": "reproduce",
            "config": config,
            "conventions": scenario.as_dict()["conventions"],
            "cost_conventions": {
                "measured": "position term of Eq. 4 on the measured output y1 = x1 + noise (paper's numbers imply it)",
                "true": "position term of Eq. 4 on the true state x1",
                "control": f"control term on the {scenario.conventions.cost_control} force",
            },
            "seeds": list(plan.seeds),
            "versions": versions(),
            "paper_costs": reproduce.PAPER_COSTS,
            "paper_source": "Sec. V-A to V-D and the captions of Figs. 3-5",
            "interval": f"{int(stats.CONFIDENCE * 100)} % Student-t interval of the mean over seeds",
            "table": summary,
            "not_ok": [{k: r[k] for k in ("controller", "input_noise", "output_noise", "seed", "status", "message")}
                       for r in rows if r["status"] != "ok"],
            "map": ({"seeds": list(map_plan.seeds), "paired_test": stats.PAIRED_TEST, "alpha": stats.ALPHA,
                     **map_result} if map_plan else None),
            "trace_seed": args.trace_seed,
            "sweep": {"n_runs": report.n_runs, "resumed_from": report.n_done_before,
                      "wall_time_s": report.wall_time_s, **report.executor},
            "wall_time_s": time.perf_counter() - t_start,
        })
        figures.figure_tissue_reference(scenario, tmp / "fig2_tissue_reference.png")
        for cond in reproduce.CONDITIONS:
            figures.figure_condition(
                {n: v for n, v in tr[cond].items()}, tr["reference"],
                tmp / f"{reproduce.FIGURE_NAMES[cond]}.png",
                title=f"{reproduce.CONDITION_TITLES[cond]}, seed {args.trace_seed}",
                costs={n: v["J"][scenario.conventions.cost_state] for n, v in tr[cond].items()},
            )
        if map_plan:
            write_map_figures(tmp, map_result, names, inputs, outputs)
    print(text)
    if map_result:
        for name, cl in map_result["claims_measured"].items():
            verdict = {True: "holds", False: "does not hold", None: "not evaluated"}[cl["holds"]]
            print(f"map ({len(map_plan.cells)} cells x {len(map_plan.seeds)} seeds), {name}: {verdict}")
    print(f"wrote {args.out}/ results.csv, results.json, table.txt, fig2-fig6 PNGs"
          + (f"; recording {args.rerun}" if args.rerun else "")
          + f" ({time.perf_counter() - t_start:.0f} s)")
    return failure_status(tables, args.out)
