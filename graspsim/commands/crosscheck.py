"""``graspsim crosscheck``: the analytic ODE against MuJoCo, largest deviation per signal.

Each controller runs the same scenario, noise and seed on both backends; the largest deviation
of position, velocity and applied force, and the relative difference of J, are printed beside
the bounds. Exit 1 if a controller exceeds them. The noise defaults to 5 % on input and output.
"""

from __future__ import annotations

import json

from graspsim.commands.helptext import description, example
from graspsim.commands.scenario_options import (
    add_noise_options,
    add_scenario_options,
    scenario_from_args,
)

EXAMPLE = 'graspsim crosscheck --controllers "pid,fldb,mpc@applied_horizon=0.1" --input-noise 1 --output-noise 1'


def add_parser(sub):
    p = sub.add_parser("crosscheck", help="run controllers on both backends and print the largest deviations",
                       description=description(__doc__), epilog=example(EXAMPLE))
    p.add_argument("--controllers", metavar="SPECS",
                   help="comma-separated controller specs to check (default: every registered one), as in map: "
                        "pid,mpc@applied_horizon=0.1")
    add_noise_options(p, default=5.0)
    add_scenario_options(p)
    p.add_argument("--tissue-callback", default="native", help="mujoco tissue force: native | python")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    return p


def main(args) -> int:
    from dataclasses import replace

    from graspsim.commands.config_file import controller_tables
    from graspsim.controllers.core.base import runnable_by_default
    from graspsim.crosscheck import POSITION_TOLERANCE, VELOCITY_TOLERANCE, compare
    from graspsim.experiments.grammar import parse_controllers
    from graspsim.experiments.specs import check_controllers

    specs = parse_controllers(args.controllers, runnable_by_default(), base=controller_tables(args))
    scenario = scenario_from_args(args)
    check_controllers(specs, "--controllers", scenario)
    rows = [replace(compare(s.name, scenario, plant_options={"tissue_callback": args.tissue_callback},
                            options=dict(s.options)), controller=s.label) for s in specs]
    if args.json:
        print(json.dumps({
            "tissue": scenario.plant_record.to_dict(),
            "input_noise": scenario.noise.input_pct, "output_noise": scenario.noise.output_pct, "seed": scenario.seed,
            "tolerance": {"position_m": POSITION_TOLERANCE, "velocity_m_s": VELOCITY_TOLERANCE},
            "rows": [{**r.__dict__, "ok": r.ok} for r in rows],
        }))
    else:
        print(f"ODE vs MuJoCo, {scenario.reference_spec.t_final:g} s at {scenario.conventions.sample_period:g} s, "
              f"noise {scenario.noise.input_pct:g}% in / {scenario.noise.output_pct:g}% out, seed {scenario.seed}, "
              f"tissue {scenario.plant_record.model}")
        print(f"{'controller':<12} {'max|dx1| m':>12} {'max|dx2| m/s':>13} {'max|du| N':>11} {'rel dJ':>10}  ok")
        for r in rows:
            print(f"{r.controller:<12} {r.position:12.3e} {r.velocity:13.3e} {r.applied_force:11.3e} "
                  f"{r.cost_rel:10.2e}  {'yes' if r.ok else 'NO'}")
        print(f"bounds: {POSITION_TOLERANCE:g} m, {VELOCITY_TOLERANCE:g} m/s")
    return 0 if all(r.ok for r in rows) else 1
