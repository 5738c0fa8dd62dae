"""``graspsim identify``: how fast fldb-adaptive learns the tissue, per noise level (issue 10 Sec. 2).

Writes ``identify.png`` (estimates with +-2 sigma bands, truth, tolerance band, convergence time),
``results.json`` (every run, the resolved configuration) and ``table.txt`` into ``--out``, and
prints the table. Estimator settings and the probe are fldb-adaptive's options:
``--set estimator=rls --set probe.signal=reference --set probe.amplitude=0.002``.
"""

from __future__ import annotations

from pathlib import Path

from graspsim.commands.common import (
    add_scenario_options,
    add_set_option,
    atomic_dir,
    check_output_dir,
    controller_tables,
    natural,
    positive_int,
    scenario_from_args,
    set_options,
    write_json,
)


def _levels(text: str) -> tuple[float, ...]:
    import argparse

    try:
        vals = tuple(float(v) for v in text.split(",") if v.strip())
    except ValueError:
        raise argparse.ArgumentTypeError(f"got {text!r}; allowed: comma-separated percentages in [0, 100]") from None
    if not vals or any(not 0.0 <= v <= 100.0 for v in vals):
        raise argparse.ArgumentTypeError(f"got {text!r}; allowed: comma-separated percentages in [0, 100]")
    return vals


def add_parser(sub):
    p = sub.add_parser("identify", help="convergence of fldb-adaptive's estimator per noise level (PNG, JSON)")
    add_set_option(p, "fldb-adaptive (estimator, ekf.*, rls.*, probe.*)")
    p.add_argument("--noise", type=_levels, default=(0.0, 1.0, 5.0),
                   help="noise levels in %%, the same on input and output (default 0,1,5)")
    p.add_argument("--seeds", type=positive_int, default=3, help="seeds per noise level (default 3)")
    p.add_argument("--first-seed", type=natural, default=0, help="first seed (default 0)")
    p.add_argument("--tolerance", type=float, default=0.05, help="relative tolerance of 'converged' (default 0.05)")
    p.add_argument("--backend", default="ode", help="ode | mujoco (default ode)")
    p.add_argument("--out", type=Path, default=Path("out/identify"), help="output folder (default out/identify)")
    add_scenario_options(p)
    return p


def main(args) -> int:
    from graspsim.errors import ConfigError
    from graspsim.experiments import identify
    from graspsim.experiments.sweep import check_controllers, parse_spec
    from graspsim.plants import BACKENDS

    if args.backend not in BACKENDS:
        raise ConfigError("--backend", args.backend, "allowed: one of " + ", ".join(BACKENDS))
    if not 0.0 < args.tolerance < 1.0:
        raise ConfigError("--tolerance", args.tolerance, "allowed: a fraction in (0, 1)")
    check_output_dir(args.out)
    scenario = scenario_from_args(args)
    spec = parse_spec("fldb-adaptive", base=controller_tables(args), extra=set_options(args), field="--set")
    check_controllers([spec], "--set", scenario)
    ctrl = spec.make()
    opts = {k: v for k, v in spec.options if not k.startswith("probe.")}
    result = identify.study(scenario, estimator=ctrl.estimator, noise_levels=args.noise,
                            seeds=range(args.first_seed, args.first_seed + args.seeds), probe=ctrl.probe,
                            tolerance=args.tolerance, options={k: v for k, v in opts.items() if k != "estimator"},
                            backend=args.backend)
    lines = identify.summary_lines(result)
    with atomic_dir(args.out) as tmp:
        identify.figure(result, tmp / "identify.png")
        write_json(tmp / "results.json", identify.jsonable(result))
        (tmp / "table.txt").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    print(f"wrote {args.out}/identify.png, results.json, table.txt")
    return 0
