"""``graspsim tune-pid``: PSO (Sec. IV-A) beside the exhaustive grid search, on the same noise.

Tunes (K_p, K_i, K_d) in the box of ``--kp``, ``--ki``, ``--kd`` on J of the closed loop under
the tuning noise, by particle swarm and, unless ``--skip-grid``, by a grid of the same box.
Prints one JSON object; ``--out`` also writes it to ``tune_pid.json`` in that folder.
"""

from __future__ import annotations

import os
from pathlib import Path

from graspsim.commands.argtypes import natural, number, percent, positive_int
from graspsim.commands.controller_options import add_set_option
from graspsim.commands.helptext import description, example
from graspsim.commands.outputs import check_output_folder, print_json_result
from graspsim.commands.scenario_options import add_scenario_options, scenario_from_args
from graspsim.errors import ConfigError

OUTPUT = "tune_pid.json"
"""The file tune-pid writes into ``--out``."""
EXAMPLE = "graspsim tune-pid --particles 16 --iterations 20 --points 8 --seed 1 --out out/tune_pid"


def add_parser(sub):
    p = sub.add_parser("tune-pid", help="tune PID gains by particle swarm and by grid search; compare",
                       description=description(__doc__), epilog=example(EXAMPLE))
    p.add_argument("--seed", type=natural, default=0, help="noise and swarm seed (default 0)")
    p.add_argument("--particles", type=positive_int, default=16, help="swarm size (default 16)")
    p.add_argument("--iterations", type=natural, default=20, help="swarm moves (default 20)")
    p.add_argument("--points", type=positive_int, default=8, help="grid points per gain (default 8)")
    p.add_argument("--tune-input-noise", type=percent, default=1.0, help="input noise during tuning, %% (default 1)")
    p.add_argument("--tune-output-noise", type=percent, default=1.0, help="output noise during tuning, %% (default 1)")
    p.add_argument("--tune-sample-period", type=number, default=None,
                   help="tune at this period in s (default: the scenario's)")
    p.add_argument("--kp", type=number, nargs=2, default=(100.0, 2000.0), metavar=("LO", "HI"))
    p.add_argument("--ki", type=number, nargs=2, default=(0.0, 8000.0), metavar=("LO", "HI"))
    p.add_argument("--kd", type=number, nargs=2, default=(0.0, 30.0), metavar=("LO", "HI"))
    p.add_argument("--threads", type=positive_int, default=os.cpu_count() or 1,
                   help="threads per swarm batch (default: the cores; the compiled loops run in parallel threads)")
    p.add_argument("--skip-grid", action="store_true", help="PSO only")
    p.add_argument("--out", type=Path, help=f"output folder: also write the JSON to {OUTPUT} there")
    add_set_option(p, "the tuned PID other than its gains (derivative=velocity, filter_ratio=5...)")
    add_scenario_options(p)
    return p


def pid_options_from_args(args):
    """The PIDOptions of ``[controller.pid]`` and ``--set``; the gains are what is tuned, so refused."""
    from dataclasses import asdict

    from graspsim.commands.config_file import controller_tables
    from graspsim.commands.controller_options import set_options
    from graspsim.controllers import make
    from graspsim.controllers.core.options import check, parse
    from graspsim.controllers.feedback.pid import PIDGains

    opts = {**controller_tables(args).get("pid", {}), **parse("pid", set_options(args), where="--set", text=True,
                                                              build=False)}
    for key in opts:
        if key in asdict(PIDGains()):
            raise ConfigError(f"pid option {key}", opts[key], "allowed: not set for tune-pid, which tunes the gains "
                                                              "(use --kp/--ki/--kd LO HI for the search box)")
    check("pid", opts, where="--set")
    return make("pid", **opts).options


def main(args) -> int:
    from graspsim.tuning import compare_pso_grid, tune_pid

    if args.list_options:
        from graspsim.commands.controller_options import print_options

        print_options("pid")
        return 0
    pid_options = pid_options_from_args(args)
    for name in ("kp", "ki", "kd"):
        lo, hi = getattr(args, name)
        if not (0 <= lo < hi):
            raise ConfigError(f"--{name}", [lo, hi], "allowed: 0 <= LO < HI")
    if args.out is not None:
        check_output_folder(args.out, OUTPUT)
    scenario = scenario_from_args(args)
    bounds = (tuple(args.kp), tuple(args.ki), tuple(args.kd))
    common = dict(bounds=bounds, seed=args.seed, noise=(args.tune_input_noise, args.tune_output_noise),
                  sample_period=args.tune_sample_period, workers=args.threads, pid_options=pid_options)
    if args.skip_grid:
        result = {"pso": tune_pid(scenario, n_particles=args.particles, iterations=args.iterations, **common).summary()}
    else:
        result = compare_pso_grid(scenario, n_particles=args.particles, iterations=args.iterations,
                                  points_per_axis=args.points, **common)
    from dataclasses import asdict

    result["pid_options"] = asdict(pid_options)
    print_json_result(result, args.out, OUTPUT)
    return 0
