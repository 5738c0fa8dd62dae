"""``graspsim map``: Fig. 6 done properly -- N seeds per cell, win probabilities, a paired test.

Every cell of the (input noise, output noise) plane runs every controller on the same seeds;
per cell the winner by mean J and whether it is significant (Wilcoxon signed-rank test against
the runner-up, alpha 0.05), under both cost conventions. Writes ``results.csv``,
``results.json`` and ``fig6_map_*.png`` into ``--out``, which holds the result store: the same
command resumes.
"""

from __future__ import annotations

import json
from pathlib import Path

from graspsim.commands.argtypes import values
from graspsim.commands.helptext import description, example
from graspsim.commands.outputs import atomic_dir, write_json
from graspsim.commands.scenario_options import add_scenario_options
from graspsim.commands.sweeping import (
    add_sweep_options,
    check_backend,
    check_size,
    controllers_from_args,
    failure_status,
    run_sweep,
    seed_range,
)
from graspsim.experiments.grammar import NOISE_LEVELS

EXAMPLE = "graspsim map --input-noise 0:10:6 --output-noise 0,5,10 --controllers pid,fldb,mpc --seeds 10 --out out/map"


def add_parser(sub):
    p = sub.add_parser("map", help="best controller over the (input, output) noise plane, with statistics (Fig. 6)",
                       description=description(__doc__), epilog=example(EXAMPLE))
    p.add_argument("--input-noise", dest="input_levels", type=values(NOISE_LEVELS), default="0:10:11",
                   metavar="LEVELS", help="input noise levels in %% of the peak force: a,b,c or START:STOP:COUNT "
                                          "(default 0:10:11)")
    p.add_argument("--output-noise", dest="output_levels", type=values(NOISE_LEVELS), default="0:10:11",
                   metavar="LEVELS", help="output noise levels in %% of the max position (default 0:10:11)")
    add_sweep_options(p, default_out="out/map", default_seeds=10)
    add_scenario_options(p)
    return p


def map_config(plan) -> dict:
    return {"command": "map", **plan.config()}


def main(args) -> int:
    from graspsim.commands.scenario_options import scenario_from_args
    from graspsim.experiments import noisemap, stats
    from graspsim.experiments.outputs import versions
    from graspsim.experiments.plan import SweepPlan
    from graspsim.experiments.store import write_csv

    inputs, outputs = args.input_levels, args.output_levels
    scenario = scenario_from_args(args)
    specs = controllers_from_args(args, scenario=scenario)
    check_size(len(inputs) * len(outputs) * len(specs) * args.seeds, args)
    plan = SweepPlan(
        controllers=specs,
        scenario=scenario,
        cells=noisemap.cells_of(inputs, outputs),
        seeds=seed_range(args),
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
    return failure_status([rows], args.out)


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
