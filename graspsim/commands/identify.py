"""``graspsim identify``: how fast fldb-adaptive learns the tissue, per noise level.

Writes ``identify.png`` (estimates with +-2 sigma bands, truth, tolerance band, convergence time),
``results.json`` (every run, the resolved configuration) and ``table.txt`` into ``--out``, and
prints the table. Estimator settings and the probe are fldb-adaptive's options:
``--set estimator=rls --set probe.signal=reference --set probe.amplitude=0.002``.
Each noise level runs seeds ``--seed`` .. ``--seed + --seeds - 1``, the same level on input and output.
"""

from __future__ import annotations

from pathlib import Path

from graspsim.commands.argtypes import natural, positive_int, values
from graspsim.commands.config_file import controller_tables
from graspsim.commands.controller_options import add_set_option, set_options
from graspsim.commands.helptext import description, example
from graspsim.commands.outputs import atomic_dir, check_output_dir, write_json
from graspsim.commands.scenario_options import add_scenario_options, scenario_from_args
from graspsim.commands.sweeping import add_max_runs_option, check_size, print_plan
from graspsim.experiments.grammar import NOISE_LEVELS

EXAMPLE = "graspsim identify --alpha 60 --model-alpha 25 --noise 0,1,5 --seeds 5 --seed 0 --out out/identify"


def add_parser(sub):
    p = sub.add_parser("identify", help="convergence of fldb-adaptive's estimator per noise level (PNG, JSON)",
                       description=description(__doc__), epilog=example(EXAMPLE))
    add_set_option(p, "fldb-adaptive (estimator, ekf.*, rls.*, probe.*)")
    p.add_argument("--noise", type=values(NOISE_LEVELS), default="0,1,5", metavar="LEVELS",
                   help="noise levels in %% of full scale, the same on input and output: a,b,c or "
                        "START:STOP:COUNT (default 0,1,5)")
    p.add_argument("--seeds", type=positive_int, default=3, help="how many seeds per noise level (default 3)")
    p.add_argument("--seed", type=natural, default=0, help="the first seed: SEED..SEED+SEEDS-1 (default 0)")
    p.add_argument("--tolerance", type=float, default=0.05, help="relative tolerance of 'converged' (default 0.05)")
    p.add_argument("--backend", default="ode", help="ode | mujoco (default ode)")
    p.add_argument("--prior-draws", action="store_true",
                   help="draw each seed's believed alpha, beta from the joint EKF's prior about the truth, "
                        "so that its initial error is what it assumes (the setting of a NEES test)")
    p.add_argument("--out", type=Path, default=Path("out/identify"), help="output folder (default out/identify)")
    add_max_runs_option(p)
    add_scenario_options(p)
    return p


def main(args) -> int:
    from graspsim.errors import ConfigError
    from graspsim.experiments import identify
    from graspsim.experiments.grammar import parse_spec
    from graspsim.experiments.plan import run_seconds
    from graspsim.experiments.specs import check_controllers
    from graspsim.plants import BACKENDS

    if args.backend not in BACKENDS:
        raise ConfigError("--backend", args.backend, "allowed: one of " + ", ".join(BACKENDS))
    if not 0.0 < args.tolerance < 1.0:
        raise ConfigError("--tolerance", args.tolerance, "allowed: a fraction in (0, 1)")
    n_runs = len(args.noise) * args.seeds
    check_size(n_runs, args)
    check_output_dir(args.out)
    scenario = scenario_from_args(args)
    spec = parse_spec("fldb-adaptive", base=controller_tables(args), extra=set_options(args), field="--set")
    check_controllers([spec], "--set", scenario)
    ctrl = spec.make()
    if args.prior_draws and ctrl.estimator != "joint_ekf":
        raise ConfigError("--prior-draws", ctrl.estimator, "allowed: only with the joint EKF (estimator=joint_ekf)")
    print_plan("identify", n_runs, 0, n_runs * run_seconds(spec, scenario, args.backend), 1)
    opts = {k: v for k, v in spec.options if not k.startswith("probe.")}
    result = identify.study(scenario, estimator=ctrl.estimator, noise_levels=args.noise,
                            seeds=range(args.seed, args.seed + args.seeds), probe=ctrl.probe,
                            tolerance=args.tolerance, options={k: v for k, v in opts.items() if k != "estimator"},
                            backend=args.backend, prior_draws=args.prior_draws)
    lines = identify.summary_lines(result)
    with atomic_dir(args.out) as tmp:
        identify.figure(result, tmp / "identify.png")
        write_json(tmp / "results.json", identify.jsonable(result))
        (tmp / "table.txt").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    print(f"wrote {args.out}/identify.png, results.json, table.txt")
    return 0
