"""``graspsim map``: Fig. 6 done properly -- N seeds per cell, win probabilities, a paired test.

Also home of the options every sweep command shares (:func:`add_sweep_options`,
:func:`executor_from_args`, :func:`open_sweep`).
"""

from __future__ import annotations

import json
from pathlib import Path

from graspsim.commands.common import add_scenario_options, atomic_dir, check_output_dir, positive_int, write_json

DEFAULT_CONTROLLERS = ("pid", "fldb", "olopt", "mpc")


def add_sweep_options(p, *, default_out: str, default_seeds: int) -> None:
    """--controllers, --seeds, --backend, --out, --workers, --scheduler, --seeds-per-task, --no-progress."""
    p.add_argument("--controllers", help="comma-separated controllers (default: " + ",".join(DEFAULT_CONTROLLERS)
                   + "); a variant takes options after @: mpc@applied_horizon=0.01@prediction_horizon=2, "
                   "named by @label=NAME (default: the text as written)")
    p.add_argument("--seeds", type=positive_int, default=default_seeds,
                   help=f"noise seeds 0..N-1 per controller and condition (default {default_seeds})")
    p.add_argument("--backend", default="ode", help="ode | mujoco (default ode)")
    p.add_argument("--out", type=Path, default=Path(default_out),
                   help=f"output folder; holds the result store, so the same command resumes (default {default_out})")
    p.add_argument("--workers", type=positive_int, help="local worker processes (default: os.cpu_count())")
    p.add_argument("--scheduler", help="run on a dask.distributed scheduler at this address (tcp://HOST:PORT)")
    p.add_argument("--seeds-per-task", type=positive_int,
                   help="seeds per task (default: sized to about 3 s of work per task)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar on stderr")


def controllers_from_args(args, default=DEFAULT_CONTROLLERS, scenario=None):
    """The controller specs of ``--controllers`` (comma-separated specs), or ``default``.

    The ``[controller.NAME]`` tables of ``--config`` apply to every spec of that name; with
    ``scenario`` each spec is also checked against it (:func:`check_controllers`), before any run.
    """
    from graspsim.commands.common import controller_tables
    from graspsim.experiments.sweep import check_controllers, parse_controllers

    specs = parse_controllers(args.controllers if args.controllers is not None else list(default), default,
                              base=controller_tables(args))
    if scenario is not None:
        check_controllers(specs, "--controllers", scenario)
    return specs


def check_backend(name: str) -> str:
    from graspsim.errors import ConfigError
    from graspsim.plants import BACKENDS

    if name not in BACKENDS:
        raise ConfigError("--backend", name, "allowed: one of " + ", ".join(BACKENDS))
    return name


def executor_from_args(args):
    from graspsim.experiments.sweep import make_executor

    return make_executor(workers=args.workers, scheduler=args.scheduler)


def open_sweep(args, config: dict):
    """Check ``--out`` and open its store for ``config`` (refused if it holds another)."""
    from graspsim.experiments.outputs import open_store

    check_output_dir(args.out)
    return open_store(args.out, config)


def run_sweep(args, plans, config: dict, description: str):
    """Open ``--out``'s store for ``config``, run ``plans`` there, return (report, [table per plan])."""
    from graspsim.experiments.sweep import execute, table

    plans = list(plans)
    store = open_sweep(args, config)
    executor = executor_from_args(args)
    try:
        report = execute(plans, store, executor, progress=not args.no_progress, description=description)
        return report, [table(p, store) for p in plans]
    finally:
        executor.close()
        store.close()


def add_parser(sub):
    p = sub.add_parser("map", help="best controller over the (input, output) noise plane, with statistics (Fig. 6)")
    p.add_argument("--input-noise", dest="input_levels", default="0:10:11",
                   help="input noise levels in %% of the peak force: START:STOP:COUNT or a,b,c (default 0:10:11)")
    p.add_argument("--output-noise", dest="output_levels", default="0:10:11",
                   help="output noise levels in %% of the max position (default 0:10:11)")
    add_sweep_options(p, default_out="out/map", default_seeds=10)
    add_scenario_options(p)
    return p


def map_config(plan) -> dict:
    return {"command": "map", **plan.config()}


def main(args) -> int:
    from graspsim.commands.common import scenario_from_args
    from graspsim.experiments import noisemap, stats
    from graspsim.experiments.outputs import versions
    from graspsim.experiments.store import write_csv
    from graspsim.experiments.sweep import SweepPlan

    inputs = noisemap.parse_levels(args.input_levels, "--input-noise")
    outputs = noisemap.parse_levels(args.output_levels, "--output-noise")
    scenario = scenario_from_args(args)
    specs = controllers_from_args(args, scenario=scenario)
    plan = SweepPlan(
        controllers=specs,
        scenario=scenario,
        cells=noisemap.cells_of(inputs, outputs),
        seeds=tuple(range(args.seeds)),
        backend=check_backend(args.backend),
        seeds_per_task=args.seeds_per_task,
    )
    report, (rows,) = run_sweep(args, [plan], map_config(plan), "map")
    names = [s.label for s in specs]
    result = summarize_map(rows, names, inputs, outputs)
    with atomic_dir(args.out) as tmp:
        write_csv(tmp / "results.csv", rows)
        write_json(tmp / "results.json", {
            "command": "map",
            "config": plan.config(),
            "conventions": scenario.as_dict()["conventions"],
            "seeds": list(plan.seeds),
            "versions": versions(),
            "sweep": {"n_runs": report.n_runs, "resumed_from": report.n_done_before,
                      "wall_time_s": report.wall_time_s, **report.executor},
            "paired_test": stats.PAIRED_TEST,
            "alpha": stats.ALPHA,
            **result,
        })
        write_map_figures(tmp, result, names, inputs, outputs)
    print_map(result, names, inputs, outputs, args.out)
    return 0


def summarize_map(rows, names, inputs, outputs) -> dict:
    """Cells and claims under both cost conventions, and the runs that did not finish."""
    from graspsim.experiments import noisemap

    cells = noisemap.cells_of(inputs, outputs)
    out = {"levels": {"input_noise": list(inputs), "output_noise": list(outputs)}}
    for conv in ("measured", "true"):
        summ = noisemap.summarize(rows, names, cells, convention=conv)
        out[f"cells_{conv}"] = summ
        out[f"claims_{conv}"] = noisemap.paper_claims(summ, names)
        out[f"coverage_{conv}"] = noisemap.coverage(summ, names)
    out["not_ok"] = [{k: r[k] for k in ("controller", "input_noise", "output_noise", "seed", "status", "message")}
                     for r in rows if r["status"] != "ok"]
    return out


def write_map_figures(folder: Path, result: dict, names, inputs, outputs, prefix: str = "fig6_map") -> None:
    from graspsim.experiments import noisemap
    from graspsim.viz import figures

    for conv in ("measured", "true"):
        win, sig, logj = noisemap.winner_grid(result[f"cells_{conv}"], inputs, outputs, names)
        figures.figure_map(win, sig, logj, inputs, outputs, names, folder / f"{prefix}_{conv}.png",
                           title=f"Fig. 6: best controller (J with the state term on the {conv} "
                                 f"{'output' if conv == 'measured' else 'state'})")


def short_names(names, width: int = 6) -> dict[str, str]:
    """Distinct names of at most ``width`` characters for a grid: the names if they fit, else their
    first ``width`` characters if those are distinct, else A, B, C... (a legend is printed)."""
    if all(len(n) <= width for n in names):
        return {n: n for n in names}
    cut = {n: n[:width] for n in names}
    if len(set(cut.values())) == len(names):
        return cut
    return {n: (chr(ord("A") + i) if i < 26 else f"C{i}") for i, n in enumerate(names)}


def print_map(result: dict, names, inputs, outputs, out) -> None:
    cells = {(c["input_noise"], c["output_noise"]): c for c in result["cells_measured"]}
    short = short_names(names)
    if any(short[n] != n for n in names):
        print("controllers: " + ", ".join(f"{short[n]}: {n}" for n in names))
    print("winner by mean J (state term on the measured output); '*' = significant (paired test, alpha 0.05)")
    print("out\\in " + " ".join(f"{x:>7g}" for x in inputs))
    for o in reversed(outputs):
        row = []
        for x in inputs:
            c = cells[(x, o)]
            row.append(f"{short[c['winner']] + ('*' if c['significant'] else ' '):>7}")
        print(f"{o:>6g} " + " ".join(row))
    for conv in ("measured", "true"):
        print(f"paper's claims (J on the {conv} {'output' if conv == 'measured' else 'state'}):")
        for name, cl in result[f"claims_{conv}"].items():
            verdict = {True: "holds", False: "does not hold", None: "not evaluated"}[cl["holds"]]
            print(f"  {name}: {verdict}  {json.dumps(cl['evidence'], default=float)}")
    from graspsim.experiments.noisemap import NEAR_FACTOR

    cov = result.get("coverage_measured", {})
    if cov:
        print(f"best or within {round((NEAR_FACTOR - 1) * 100)} % of the best (mean J; significant: one-sided "
              "Wilcoxon, alpha 0.05):")
        for n, c in cov.items():
            worst = c["missed"][0] if c["missed"] else None
            tail = f"; worst miss {worst['ratio']:.3g}x at ({worst['input_noise']:g} %, {worst['output_noise']:g} %)" \
                if worst else ""
            print(f"  {n}: {c['within']}/{c['cells']} cells ({c['within_significant']} significant){tail}")
    if result["not_ok"]:
        print(f"{len(result['not_ok'])} runs did not finish (J = inf): see results.json 'not_ok'")
    print(f"wrote {out}/results.csv, results.json, fig6_map_*.png")
