"""``graspsim benchmark``: your controller beside the built-ins, over a suite of named tasks.

Each task (``paper``, ``noise-plane``, ``stiffness``, ``viscoelastic``, ``patients``; ``--tasks``
picks some, ``NAME@VERSION`` a version) is a family of scenarios; every controller runs every
scenario on the same seeds. The scorecard gives, per task and cell, each controller's J over the
best, whether it is the best or within 10 % (one-sided paired Wilcoxon test), wins, divergences,
failures, the peak tissue force, its overshoot over the hold, the time above ``--damage-threshold``
and the CPU time per run; per task one summary line per controller. It is written to ``--out`` as
``scorecard.json``, ``scorecard.md`` and ``scorecard.png``, beside the result store: the built-ins'
runs are computed once and reused, so benchmarking your controller (``--controller``) in the same
folder runs only its runs, and an interrupted benchmark resumes.

A controller is a built-in name, an installed entry point or ``package.module:ClassName``; a run in
which it raises, returns NaN or a wrong shape, or exceeds ``--time-limit`` is recorded as failed,
the rest of the scorecard is complete, and the command exits 1 naming the failures.
"""

from __future__ import annotations

import sys
from pathlib import Path

from graspsim.commands.argtypes import number, positive_int
from graspsim.commands.helptext import description, example
from graspsim.commands.outputs import atomic_dir, write_json
from graspsim.commands.sweeping import add_max_runs_option, add_time_limit_option, check_backend, failure_status

EXAMPLE = "graspsim benchmark --controller examplepkg.controller:PDFeedforward --quick --out out/benchmark"
DEFAULT_TIME_LIMIT = 600.0
"""Wall seconds a benchmark run may take by default (the slowest built-in takes ~5 s)."""


def add_parser(sub):
    from graspsim.benchmark import BUILTIN_SUITE, DEFAULT_DAMAGE_THRESHOLD, TASKS

    p = sub.add_parser("benchmark", help="score controllers over the named tasks (JSON, Markdown, PNG scorecard)",
                       description=description(__doc__), epilog=example(EXAMPLE))
    p.add_argument("--controller", dest="extra", action="append", default=[], metavar="SPEC",
                   help="a controller to score beside the built-ins (repeatable): a name, an entry point or "
                        "package.module:ClassName, options after @ (NAME@KEY=VALUE)")
    p.add_argument("--controllers", metavar="SPECS",
                   help="the built-ins to score beside, a comma list (default: " + ",".join(BUILTIN_SUITE) + ")")
    p.add_argument("--tasks", metavar="TASKS", help="comma list of tasks, NAME or NAME@VERSION (default: all: "
                                                    + ", ".join(TASKS) + ")")
    p.add_argument("--quick", action="store_true", help="a reduced size of every task (a smoke test; its runs are "
                                                        "reused by the full benchmark)")
    p.add_argument("--damage-threshold", type=number, default=DEFAULT_DAMAGE_THRESHOLD, metavar="NEWTONS",
                   help=f"tissue force counted as risking damage, in N (default {DEFAULT_DAMAGE_THRESHOLD:g}: the "
                        "paper's full scale)")
    p.add_argument("--patients", type=int, metavar="N", help="patients of the population in the patients task "
                                                              "(default 50; quick: the first 3)")
    p.add_argument("--backend", default="ode", help="ode | mujoco (default ode)")
    p.add_argument("--out", type=Path, default=Path("out/benchmark"),
                   help="output folder; holds the result store (default out/benchmark)")
    p.add_argument("--workers", type=positive_int, help="local worker processes (default: os.cpu_count())")
    p.add_argument("--scheduler", help='run on a dask.distributed scheduler at this address (needs pip install '
                                       '"graspsim[dask]"; the workers must be able to import every controller)')
    p.add_argument("--seeds-per-task", type=positive_int, help="seeds per task (default: sized to ~3 s of work)")
    add_time_limit_option(p, DEFAULT_TIME_LIMIT)
    add_max_runs_option(p)
    p.add_argument("--no-progress", action="store_true", help="no progress bar on stderr")
    return p


def specs_from_args(args, scenario):
    """The built-in suite (``--controllers``) and the extra ``--controller`` specs, each checked
    against ``scenario`` (options that do not fit it are refused before any run)."""
    from graspsim.benchmark import BUILTIN_SUITE
    from graspsim.commands.config_file import controller_tables
    from graspsim.experiments.grammar import parse_controllers, parse_spec
    from graspsim.experiments.specs import check_controllers

    base = controller_tables(args)
    specs = list(parse_controllers(args.controllers, BUILTIN_SUITE, base=base))
    for text in args.extra:
        spec = parse_spec(text, base=base, field="--controller")
        if spec.label not in {s.label for s in specs}:
            specs.append(spec)
    check_controllers(specs, "--controller", scenario)
    return tuple(specs)


def main(args) -> int:
    from graspsim import benchmark
    from graspsim.benchmark import render
    from graspsim.commands.sweeping import run_sweep
    from graspsim.experiments.outputs import versions
    from graspsim.experiments.plan import code_version
    from graspsim.presets import Scenario

    tasks = benchmark.parse_tasks(args.tasks)
    backend = check_backend(args.backend)
    specs = specs_from_args(args, Scenario())
    # refuses a damage threshold <= 0 and a population of 0, before any work
    planned = benchmark.plan(tasks, specs, quick=args.quick, backend=backend, damage_threshold=args.damage_threshold,
                             patients=args.patients, seeds_per_task=args.seeds_per_task)
    plans = [u.plan for _, units in planned for u in units]
    config = {"command": "benchmark", "backend": backend, "version": code_version()}
    report, flat = run_sweep(args, plans, config, "benchmark")
    tables, i = [], 0
    for _, units in planned:  # the tables of the units, task by task
        tables.append(flat[i:i + len(units)])
        i += len(units)
    labels = [s.label for s in specs]
    card = benchmark.build_scorecard(planned, tables, labels, damage_threshold=args.damage_threshold, quick=args.quick,
                                     backend=backend)
    card["sweep"] = {"n_runs": report.n_runs, "resumed_from": report.n_done_before,
                     "wall_time_s": report.wall_time_s, **report.executor}
    card["versions"] = versions()
    card["controller_specs"] = [s.as_dict() for s in specs]
    with atomic_dir(args.out) as tmp:
        write_json(tmp / "scorecard.json", card)
        (tmp / "scorecard.md").write_text(render.markdown(card) + "\n")
        render.figure(card, tmp / "scorecard.png")
    render.print_summary(card)
    print(f"wrote {args.out}/scorecard.json, scorecard.md, scorecard.png ({report.n_ran} runs in "
          f"{report.wall_time_s:.0f} s, {report.n_done_before} reused)", file=sys.stderr)
    return failure_status(flat, args.out)
