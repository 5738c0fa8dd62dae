"""``graspsim mismatch``: the best controller over the error of the controllers' tissue model.

The axes are the true alpha and beta over the model's (log-spaced); the model is the
``--model-*`` tissue (default: the plant's, the paper's liver). With ``--tissue qlv`` the
plant relaxes and the axes are the relaxation time scale and fraction (``--tau-scale``,
``--relaxation``) under the exponential model of its elastic response. Per cell: mean J,
win probabilities and the paired test, as ``graspsim map`` (:mod:`graspsim.experiments.mismatch`).
The noise is one level on input and one on output (default 5 %, Sec. V's).
"""

from __future__ import annotations

import json

from graspsim.commands.argtypes import one_value
from graspsim.commands.helptext import description, example
from graspsim.commands.map import short_names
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

EXAMPLE = ("graspsim mismatch --alpha-scale 0.33:3:9 --beta-scale 0.33:3:9 --input-noise 5 --output-noise 5 "
           "--controllers pid,fldb,mpc,mpc@model=truth --seeds 10 --out out/mismatch")


def add_parser(sub):
    p = sub.add_parser("mismatch", help="best controller over the model error of alpha and beta (robustness map)",
                       description=description(__doc__), epilog=example(EXAMPLE))
    p.add_argument("--alpha-scale",
                   help="true alpha over the model's: LO:HI:N log-spaced, a,b,c or one number (default 0.33:3:9)")
    p.add_argument("--beta-scale",
                   help="true beta over the model's: LO:HI:N log-spaced, a,b,c or one number (default 0.33:3:9)")
    p.add_argument("--tau-scale",
                   help="with --tissue qlv: every relaxation time tau_i over the plant record's, LO:HI:N "
                        "log-spaced, a,b,c or one number (default 0.1:10:7)")
    p.add_argument("--relaxation",
                   help="with --tissue qlv: the relaxation fraction sum g_i in [0, 1) (the terms keep their "
                        "proportions; 0 is the exponential law), LO:HI:N linear, a,b,c or one number (default 0:0.8:7)")
    p.add_argument("--input-noise", dest="noise_in", type=one_value(NOISE_LEVELS), default=5.0, metavar="LEVEL",
                   help="input noise std in %% of the peak force, one level (default 5)")
    p.add_argument("--output-noise", dest="noise_out", type=one_value(NOISE_LEVELS), default=5.0, metavar="LEVEL",
                   help="output noise std in %% of the (true) max position, one level (default 5)")
    add_sweep_options(p, default_out="out/mismatch", default_seeds=10, default_codegen="off")
    add_scenario_options(p)
    return p


def main(args) -> int:
    from graspsim.commands.scenario_options import scenario_from_args
    from graspsim.experiments import mismatch, stats
    from graspsim.experiments.outputs import versions
    from graspsim.experiments.store import CSV_FIELDS, write_csv

    scenario = scenario_from_args(args)
    form, a_scales, b_scales = map_axes(args, scenario)
    axes = mismatch.FORMS[form]
    specs = controllers_from_args(args, scenario=scenario)
    noise = (args.noise_in, args.noise_out)
    check_size(len(a_scales) * len(b_scales) * len(specs) * args.seeds, args)
    cell_plans = mismatch.plans(specs, scenario, a_scales, b_scales, noise, seed_range(args),
                                backend=check_backend(args.backend), seeds_per_task=args.seeds_per_task, form=form)
    config = mismatch_config(scenario, cell_plans, a_scales, b_scales, noise, form=form)
    report, tables = run_sweep(args, [p for _, p in cell_plans], config, "mismatch")
    rows = [r for (cell, _), t in zip(cell_plans, tables) for r in mismatch.tag_rows(cell, t, axes)]
    names = [s.label for s in specs]
    cells = mismatch.cells_of(a_scales, b_scales)
    result = {"form": form, "scales": {axes[0]: list(a_scales), axes[1]: list(b_scales)},
              "noise": {"input_noise": noise[0], "output_noise": noise[1]}}
    twins = mismatch.shared_twins(specs)
    for conv in ("measured", "true"):
        summ = mismatch.summarize(rows, names, cells, convention=conv, axes=axes)
        result[f"cells_{conv}"] = summ
        result[f"robustness_{conv}"] = mismatch.robustness(summ, names, axes)
        result[f"learning_{conv}"] = mismatch.learning_goal(summ, names, axes, twins=twins)
    result["not_ok"] = [{k: r[k] for k in ("controller", *axes, "seed", "status", "message")}
                        for r in rows if r["status"] != "ok"]
    result["cpu_per_run"] = mismatch.cpu_per_run(rows, names)
    with atomic_dir(args.out) as tmp:
        write_csv(tmp / "results.csv", rows, fields=axes + CSV_FIELDS)
        write_json(tmp / "results.json", {
            "command": "mismatch",
            "config": config,
            "conventions": scenario.as_dict()["conventions"],
            "seeds": list(seed_range(args)),
            "versions": versions(),
            "sweep": {"n_runs": report.n_runs, "resumed_from": report.n_done_before,
                      "wall_time_s": report.wall_time_s, **report.executor},
            "paired_test": stats.PAIRED_TEST,
            "alpha": stats.ALPHA,
            **result,
        })
        write_figures(tmp, result, names, a_scales, b_scales)
    print_mismatch(result, names, a_scales, b_scales, args.out)
    return failure_status(tables, args.out)


def map_axes(args, scenario):
    """(form, x values, y values) of the map, checked before any work.

    The plant's tissue chooses the form: the exponential (default) takes --alpha-scale and
    --beta-scale, ``qlv`` takes --tau-scale and --relaxation; the other form's axes, or another
    plant tissue, exit 2.
    """
    from graspsim.errors import ConfigError
    from graspsim.experiments import grammar, mismatch

    plant = scenario.plant_tissue
    ab = {"--alpha-scale": args.alpha_scale, "--beta-scale": args.beta_scale}
    qv = {"--tau-scale": args.tau_scale, "--relaxation": args.relaxation}
    if plant is None:
        for flag, value in qv.items():
            if value is not None:
                raise ConfigError(flag, value, "allowed: with --tissue qlv only (the exponential plant's map "
                                               "takes --alpha-scale and --beta-scale)")
        return ("alpha_beta",
                grammar.parse_scales(args.alpha_scale or "0.33:3:9", "--alpha-scale"),
                grammar.parse_scales(args.beta_scale or "0.33:3:9", "--beta-scale"))
    if plant.model != "qlv":
        raise ConfigError("--tissue", plant.model, "allowed: exponential (the --alpha-scale/--beta-scale map) "
                                                   "or qlv (the --tau-scale/--relaxation map)")
    for flag, value in ab.items():
        if value is not None:
            raise ConfigError(flag, value, "allowed: with the exponential plant only (--tissue qlv maps "
                                           "--tau-scale and --relaxation)")
    mismatch.qlv_base(scenario)  # fractions with a positive sum, before any work
    return ("qlv",
            grammar.parse_scales(args.tau_scale or "0.1:10:7", "--tau-scale"),
            grammar.parse_fractions(args.relaxation or "0:0.8:7", "--relaxation"))


def mismatch_config(scenario, cell_plans, a_scales, b_scales, noise, form: str = "alpha_beta") -> dict:
    """What defines the map (its store refuses another): the model, the scales, and every cell's plan."""
    from graspsim.experiments import mismatch

    ax, ay = mismatch.FORMS[form]
    first = cell_plans[0][1].config()
    out = {
        "command": "mismatch",
        "model": scenario.as_dict()["model"],
        ax: list(a_scales),
        ay: list(b_scales),
        "noise": list(noise),
        "controllers": first["controllers"],
        "seeds": first["seeds"],
        "backend": first["backend"],
        "version": first["version"],
        "cells": [{ax: c[0], ay: c[1], "scenario": p.config()["scenario"]} for c, p in cell_plans],
    }
    if form != "alpha_beta":  # the alpha/beta form's config has no form entry
        out["form"] = form
        out["plant_tissue"] = scenario.plant_tissue.to_dict()
    return out


LABELS = {
    "alpha_scale": "alpha_true / alpha_model",
    "beta_scale": "beta_true / beta_model",
    "tau_scale": "tau_i / tau_i default (every term)",
    "relaxation": "relaxation fraction sum g_i",
}


def write_figures(folder, result, names, a_scales, b_scales) -> None:
    import numpy as np

    from graspsim.experiments import mismatch, noisemap
    from graspsim.viz import figures

    axes = mismatch.FORMS[result["form"]]
    n_in, n_out = result["noise"]["input_noise"], result["noise"]["output_noise"]
    what = "model error" if result["form"] == "alpha_beta" else "relaxation under an exponential model"
    for conv in ("measured", "true"):
        win, sig, logj = noisemap.winner_grid(result[f"cells_{conv}"], a_scales, b_scales, names, axes=axes)
        figures.figure_map(
            win, sig, logj, a_scales, b_scales, names, folder / f"mismatch_map_{conv}.png",
            title=f"best controller over {what}, {n_in:g} % input / {n_out:g} % output noise "
                  f"(J on the {conv} {'output' if conv == 'measured' else 'state'})",
            xlabel=LABELS[axes[0]], ylabel=LABELS[axes[1]],
            log_axes=True if result["form"] == "alpha_beta" else (True, False),
        )
    learn = result.get("learning_measured") or {}
    if learn and result["form"] == "alpha_beta":  # J over the known model's, per learner
        ratios = {}
        for n, g in learn.items():
            r = {(row[axes[0]], row[axes[1]]): row["ratio"] for row in g["ratios"]}
            ratios[n] = np.array([[r[(a, b)] for a in a_scales] for b in b_scales])
        figures.figure_learning(ratios, {n: g["known"] for n, g in learn.items()}, a_scales, b_scales,
                                folder / "mismatch_learning_measured.png",
                                title=f"learning controllers over the known model, {n_in:g} % input / "
                                      f"{n_out:g} % output noise",
                                xlabel=LABELS[axes[0]], ylabel=LABELS[axes[1]])


def print_mismatch(result, names, a_scales, b_scales, out) -> None:
    from graspsim.experiments import mismatch

    ax, ay = mismatch.FORMS[result["form"]]
    cells = {(c[ax], c[ay]): c for c in result["cells_measured"]}
    short = short_names(names)
    if any(short[n] != n for n in names):
        print("controllers: " + ", ".join(f"{short[n]}: {n}" for n in names))
    print("winner by mean J (state term on the measured output); '*' = significant (paired test, alpha 0.05)")
    corner = "b\\a   " if result["form"] == "alpha_beta" else "R\\tau "
    print(corner + " " + " ".join(f"{x:>7.3g}" for x in a_scales))
    for b in reversed(b_scales):
        row = [f"{short[cells[(a, b)]['winner']] + ('*' if cells[(a, b)]['significant'] else ' '):>7}"
               for a in a_scales]
        print(f"{b:>6.3g} " + " ".join(row))
    rob = result["robustness_measured"]
    print(f"J over the known-model J (cell {rob['known_model_cell']}): median, worst (cell)")
    for n in names:
        r = rob["per_controller"][n]
        print(f"  {n}: known {r['known_model_J']:.3g}, median x{r['median_ratio']:.3g}, worst x{r['max_ratio']:.3g} "
              f"at {r['worst_cell']}"
              + (f", diverged in {len(r['cells_diverged'])} cells" if r["cells_diverged"] else ""))
    print(f"cells won: {json.dumps(rob['cells_won'])}, significant: {json.dumps(rob['significant_cells_won'])}")
    for n, g in result.get("learning_measured", {}).items():
        print(f"{n} over {g['known']}: within {100 * (g['factor'] - 1):.0f} % in {g['within']}/{g['cells']} cells "
              f"(median x{g['median_ratio']:.3g}, worst x{g['max_ratio']:.3g} at {g['worst_cell']})"
              + (f"; better than {g['nominal']} in {g['beats_nominal']}/{g['nominal_loses']} cells where "
                 f"{g['nominal']} loses more than {100 * (g['factor'] - 1):.0f} %" if g["nominal"] else ""))
        ratio = {(r[ax], r[ay]): r["ratio"] for r in g["ratios"]}
        print(corner + " " + " ".join(f"{x:>7.3g}" for x in a_scales))
        for b in reversed(b_scales):
            print(f"{b:>6.3g} " + " ".join(f"{ratio[(a, b)]:>7.3g}" for a in a_scales))
    if result["not_ok"]:
        print(f"{len(result['not_ok'])} runs did not finish (J = inf): see results.json 'not_ok'")
    print(f"wrote {out}/results.csv, results.json, mismatch_map_*.png"
          + (", mismatch_learning_measured.png"
             if result.get("learning_measured") and result["form"] == "alpha_beta" else ""))
