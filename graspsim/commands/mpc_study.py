"""``graspsim mpc-study``: MPC's J against t_p and t_a under noise, solve time as the price (Sec. V-E).

Every pair of a prediction horizon t_p and an applied horizon t_a <= t_p is one MPC variant;
each runs under the chosen noise conditions on the same seeds, beside a reference controller.
Writes ``results.csv``, ``results.json`` and ``mpc_study_*.png`` into ``--out``.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

from graspsim.commands.argtypes import positive_int, values
from graspsim.commands.controller_options import add_set_option
from graspsim.commands.helptext import description, example
from graspsim.commands.outputs import atomic_dir, write_json
from graspsim.commands.scenario_options import add_scenario_options
from graspsim.commands.sweeping import (
    add_sweep_options,
    check_backend,
    check_size,
    failure_status,
    run_sweep,
    seed_range,
)
from graspsim.experiments.grammar import TIMES

EXAMPLE = ("graspsim mpc-study --prediction-horizons 0.5,1,2 --applied-horizons 0.1:0.5:2 "
           "--conditions none,both --seeds 3 --out out/mpc_study")


def add_parser(sub):
    p = sub.add_parser("mpc-study", aliases=["mpc_study"],
                       help="MPC cost against prediction and applied horizons, with solve times (Sec. V-E)",
                       description=description(__doc__), epilog=example(EXAMPLE))
    p.add_argument("--prediction-horizons", type=values(TIMES), default="0.5,1,2", metavar="TIMES",
                   help="t_p values in s: a,b,c or START:STOP:COUNT (default 0.5,1,2)")
    p.add_argument("--applied-horizons", type=values(TIMES), default="0.1,0.5,1", metavar="TIMES",
                   help="t_a values in s, each <= t_p, as --prediction-horizons (default 0.1,0.5,1)")
    p.add_argument("--conditions", default="none,input,both",
                   help="noise conditions: none, input, output, both (5 %%, as in Sec. V; default none,input,both)")
    p.add_argument("--reference", default="olopt",
                   help="controller drawn as the reference ('' for none), optionally with options: "
                        "olopt@control_interval=0.005")
    add_set_option(p, "MPC at every (t_p, t_a) (not the horizons)")
    p.add_argument("--rerun", type=Path, help="write a rerun recording (.rrd) of one seed per (t_p, t_a, condition)")
    p.add_argument("--rerun-stride", type=positive_int, default=10, help="log every N-th sample (default 10)")
    add_sweep_options(p, default_out="out/mpc_study", default_seeds=3)
    add_scenario_options(p)
    return p


def main(args) -> int:
    from graspsim.commands.config_file import controller_tables
    from graspsim.commands.controller_options import print_options, set_options
    from graspsim.commands.scenario_options import scenario_from_args
    from graspsim.controllers.core.options import parse
    from graspsim.errors import ConfigError
    from graspsim.experiments import mpc_study, reproduce
    from graspsim.experiments.grammar import parse_spec
    from graspsim.experiments.outputs import versions
    from graspsim.experiments.plan import SweepPlan
    from graspsim.experiments.specs import check_controllers
    from graspsim.experiments.store import write_csv
    from graspsim.viz import figures

    t_start = time.perf_counter()
    if args.controllers is not None:
        raise ConfigError("--controllers", args.controllers, "allowed: not with mpc-study (it sweeps MPC's horizons)")
    tps, tas = args.prediction_horizons, args.applied_horizons
    conds = [c.strip() for c in args.conditions.split(",") if c.strip()]
    for c in conds:
        if c not in reproduce.CONDITIONS:
            raise ConfigError("--conditions", c, "allowed: " + ", ".join(reproduce.CONDITIONS))
    if args.list_options:
        print_options("mpc")
        return 0
    tables = controller_tables(args)
    mpc_options = {**tables.get("mpc", {}), **parse("mpc", set_options(args), where="--set", text=True, build=False)}
    for swept, flag in (("prediction_horizon", "--prediction-horizons"), ("applied_horizon", "--applied-horizons")):
        if swept in mpc_options:
            raise ConfigError(f"mpc option {swept}", mpc_options[swept],
                              f"allowed: not set for mpc-study, which sweeps it (use {flag})")
    reference = parse_spec(args.reference, base=tables, field="--reference") if args.reference else None
    specs, pairs = mpc_study.specs(tps, tas, reference=reference, options=mpc_options)
    if not pairs:
        raise ConfigError("--applied-horizons", ",".join(f"{t:g}" for t in tas),
                          "allowed: at least one t_a <= some t_p")
    check_size(len(specs) * len(conds) * args.seeds, args)
    scenario = scenario_from_args(args)
    for s in specs:  # options checked by MPC itself (e.g. t_a a multiple of its control interval)
        check_controllers([s], "--set" if s.name == "mpc" else "--reference", scenario)
    reference = reference.label if reference else None
    cells = {c: reproduce.CONDITIONS[c] for c in conds}
    plan = SweepPlan(controllers=tuple(specs), scenario=scenario, cells=tuple(cells.values()),
                     seeds=seed_range(args), backend=check_backend(args.backend),
                     seeds_per_task=args.seeds_per_task)
    config = {"command": "mpc-study", **plan.config()}
    report, (rows,) = run_sweep(args, [plan], config, "mpc-study")
    result = {conv: mpc_study.summarize(rows, pairs, cells, convention=conv, reference=reference)
              for conv in ("measured", "true")}

    if args.rerun is not None:
        from graspsim.viz import recording

        print("re-running seed 0 of each (t_p, t_a) for the recording", file=sys.stderr)
        with recording.Recorder(args.rerun) as rec:
            reproduce.traces(specs, scenario, backend=args.backend, seed=0, conditions=conds,
                             on_rollout=lambda c, n, r: rec.log_rollout(c, n, r, stride=args.rerun_stride))

    with atomic_dir(args.out) as tmp:
        write_csv(tmp / "results.csv", rows)
        write_json(tmp / "results.json", {
            "command": "mpc-study", "config": config, "conventions": scenario.as_dict()["conventions"],
            "seeds": list(plan.seeds), "versions": versions(), "conditions": cells,
            "solve_time": "median over runs of each run's median per-solve wall time (MPC info()['solves'])",
            **result,
            "sweep": {"n_runs": report.n_runs, "resumed_from": report.n_done_before,
                      "wall_time_s": report.wall_time_s, **report.executor},
        })
        for conv in ("measured", "true"):
            figures.figure_mpc_study(result[conv]["points"], tmp / f"mpc_study_{conv}.png",
                                     reference_costs=result[conv]["reference"])
    res = result["measured"]
    print("MPC study, J (state term on the measured output), mean over seeds; solve time median per solve")
    print(f"{'condition':<9} {'t_p [s]':>7} {'t_a [s]':>7} {'mean J':>10} {'solve [ms]':>10} {'solves/run':>10}")
    for p in res["points"]:
        st = f"{p['solve_median_s'] * 1e3:.2f}" if p["solve_median_s"] is not None else "-"
        ns = f"{p['solves_per_run']:.0f}" if p["solves_per_run"] is not None else "-"
        print(f"{p['condition']:<9} {p['prediction_horizon']:>7g} {p['applied_horizon']:>7g} "
              f"{p['mean']:>10.3e} {st:>10} {ns:>10}")
    for cond, ref in res["reference"].items():
        print(f"reference {cond}: " + ", ".join(f"{k} {v:.3e}" for k, v in ref.items()))
    for name, cl in res["claims"].items():
        verdict = {True: "holds", False: "does not hold", None: "not evaluated"}[cl["holds"]]
        print(f"claim {name}: {verdict}")
        for c in cl.get("evidence", []) if name == "smaller_ta_resists_noise" else []:
            print(f"  {c['condition']}, t_p {c['prediction_horizon']:g} s: J at t_a = "
                  + ", ".join(f"{a:g} s {m:.3e}" for a, m in zip(c["applied_horizons"], c["means"]))
                  + f" -> smallest t_a {'better' if c['smallest_ta_better'] else 'worse'} (p = {c['p_value']:.3g})")
    print(f"wrote {args.out}/ results.csv, results.json, mpc_study_*.png"
          + (f"; recording {args.rerun}" if args.rerun else "") + f" ({time.perf_counter() - t_start:.0f} s)")
    return failure_status([rows], args.out)
