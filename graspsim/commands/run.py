"""``graspsim run``: one closed-loop run; prints J, optionally writes the trajectory.

One controller (a spec: ``NAME@KEY=VALUE...``) on one backend, at one input and one output
noise level and one seed. Prints J of Eq. 4 under both cost conventions (``--json``: one
object); ``--out`` writes ``trajectory.csv`` and ``config.json`` into a folder, ``--rerun`` a
recording.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from graspsim.commands.argtypes import positive_int
from graspsim.commands.config_file import controller_tables
from graspsim.commands.controller_options import add_set_option, print_options, set_options
from graspsim.commands.helptext import description, example
from graspsim.commands.outputs import atomic_dir, check_output_dir, write_json
from graspsim.commands.scenario_options import (
    add_noise_options,
    add_scenario_options,
    scenario_from_args,
)

EXAMPLE = "graspsim run --controller mpc@applied_horizon=0.01 --input-noise 5 --output-noise 5 --seed 3 --json"


def add_parser(sub):
    p = sub.add_parser("run", help="run one controller on one backend and print J (Eq. 4)",
                       description=description(__doc__), epilog=example(EXAMPLE))
    p.add_argument("--controller", default="feedforward",
                   help="controller name (see --list) or import path package.module:Class, optionally with options: "
                        "mpc@applied_horizon=0.01")
    add_set_option(p)
    p.add_argument("--backend", default="ode", help="ode | mujoco (default ode)")
    add_noise_options(p)
    add_scenario_options(p)
    p.add_argument("--mjcf", type=Path, help="MJCF model for the mujoco backend (default mjcf/grasper.xml)")
    p.add_argument("--tissue-callback", default="native", help="mujoco tissue force: native | python")
    p.add_argument("--plain", action="store_true", help="run the plain Python loop instead of the compiled one")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--out", type=Path, help="folder for trajectory.csv and config.json")
    p.add_argument("--rerun", type=Path, help="write a rerun recording (.rrd) of the run")
    p.add_argument("--rerun-stride", type=positive_int, default=None,
                   help="log every N-th sample to the recording (default: one per ms, every sample at >= 1 ms)")
    p.add_argument("--list", action="store_true", help="list the controllers and exit")
    return p


def run_options(args) -> dict:
    """Plant options from the command line."""
    opts = {}
    if args.backend == "mujoco":
        opts = {"tissue_callback": args.tissue_callback}
        if args.mjcf is not None:
            opts["mjcf_path"] = args.mjcf
    return opts


def summary(rollout, scenario, spec) -> dict:
    """The JSON record of one run."""
    record = {
        "controller": rollout.controller,
        "label": spec.label,
        "options": dict(spec.options),
        "backend": rollout.backend,
        "input_noise": scenario.noise.input_pct,
        "output_noise": scenario.noise.output_pct,
        "seed": scenario.seed,
        "conventions": scenario.as_dict()["conventions"],
        "tissue": scenario.as_dict()["tissue"],  # the plant's (truth)
        "model": scenario.as_dict()["model"],  # the controllers' (belief)
        "plant_tissue": scenario.plant_record.to_dict(),  # the truth's tissue law
        "model_tissue": scenario.belief_record.to_dict(),  # the belief's tissue law
        "cost_convention": rollout.cost_convention,
        "J": rollout.cost.total,
        "cost": rollout.cost.as_dict(),
        "costs": {k: c.as_dict() for k, c in rollout.costs.items()},
        "path": rollout.path,
        "wall_time_s": rollout.wall_time,
    }
    if "estimates" in rollout.controller_info:  # an adaptive controller: what it learned, with its sigma
        record["estimates"] = rollout.controller_info["estimates"]
    return record


def write_trajectory(path: Path, r) -> None:
    """trajectory.csv: t, x1, x2, x1_ref, x2_ref, y, u_cmd, u_applied (one row per sample, SI units)."""
    n = r.u_cmd.shape[0]
    cols = np.column_stack([r.t[:n], r.x[:n, 0], r.x[:n, 1], r.x_ref[:n, 0], r.x_ref[:n, 1], r.y[:, 0],
                            r.u_cmd, r.u_applied])
    np.savetxt(path, cols, delimiter=",", header="t,x1,x2,x1_ref,x2_ref,y,u_cmd,u_applied", comments="", fmt="%.17g")


def main(args) -> int:
    from graspsim.controllers import available
    from graspsim.controllers.core.base import controller_class
    from graspsim.errors import ConfigError
    from graspsim.experiments.grammar import parse_spec
    from graspsim.experiments.specs import check_controllers
    from graspsim.plants import BACKENDS
    from graspsim.runner import run

    if args.list:
        print("\n".join(available()))
        return 0
    name = args.controller.partition("@")[0].strip()
    controller_class(name, "--controller")  # a built-in, an entry point, or an import path that imports
    if args.list_options:
        print_options(name)
        return 0
    if args.backend not in BACKENDS:
        raise ConfigError("--backend", args.backend, "allowed: one of " + ", ".join(BACKENDS))
    if args.out is not None:
        check_output_dir(args.out)
    if args.rerun is not None and args.rerun.suffix != ".rrd":
        raise ConfigError("--rerun", str(args.rerun), "allowed: a file name ending in .rrd")
    scenario = scenario_from_args(args)
    # options: [controller.NAME] of --config, then NAME@KEY=VALUE, then --set KEY=VALUE
    spec = parse_spec(args.controller, base=controller_tables(args), extra=set_options(args), field="--controller")
    scenario = spec.scenario_for(scenario)  # NAME@model=truth: the twin on the truth's model, as in the sweeps
    check_controllers([spec], "--controller", scenario)
    controller = spec.make()
    rollout = run(controller, scenario, backend=args.backend, fast=False if args.plain else None,
                  plant_options=run_options(args))
    record = summary(rollout, scenario, spec)
    if args.out is not None:
        with atomic_dir(args.out) as tmp:
            write_trajectory(tmp / "trajectory.csv", rollout)
            write_json(tmp / "config.json", {**rollout.config, "controller_spec": spec.as_dict(), "result": record})
    if args.rerun is not None:
        from graspsim.viz import recording

        dt = scenario.conventions.sample_period
        stride = args.rerun_stride or max(1, int(round(1e-3 / dt)))
        recording.save_rollouts(args.rerun, {("run", spec.label): rollout}, stride=stride)
    if args.json:
        print(json.dumps(record, default=float))
    else:
        other = "true" if rollout.cost_convention == "measured" else "measured"
        c = rollout.cost
        print(
            f"{spec.label} on {rollout.backend}: J = {c.total:.4e} "
            f"(position {c.position:.3e}, velocity {c.velocity:.3e}, control {c.control:.3e}; "
            f"state term on the {rollout.cost_convention} output); "
            f"J on the {other} state = {rollout.costs[other].total:.4e}"
        )
    return 0
