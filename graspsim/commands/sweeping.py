"""The options and the run of every sweep command (``map``, ``mismatch``, ``mpc-study``, ``reproduce``).

Before any work a sweep prints one line with its plan on stderr: the number of runs, how many
the store holds already, and a rough time from the cost model that sizes the tasks
(:func:`graspsim.experiments.plan.run_seconds`). A sweep of more than ``--max-runs`` runs
(default :data:`DEFAULT_MAX_RUNS`) is refused before anything is built or written.
"""

from __future__ import annotations

import sys
from contextlib import contextmanager
from pathlib import Path

from graspsim.commands.argtypes import natural, positive_float, positive_int
from graspsim.errors import ConfigError

DEFAULT_CONTROLLERS = ("pid", "fldb", "olopt", "mpc")

DEFAULT_MAX_RUNS = 100_000
"""Runs a sweep may have without ``--max-runs``: hours of work for feedback laws on 2 cores."""


def add_max_runs_option(p) -> None:
    p.add_argument("--max-runs", type=positive_int, default=DEFAULT_MAX_RUNS,
                   help=f"refuse a sweep of more runs than this, before any work (default {DEFAULT_MAX_RUNS})")


CODEGEN_HELP = {
    "auto": "auto: where a C compiler is found, MPC's solvers evaluate their CasADi functions as compiled C, "
            "built once per machine (~20-30 s the first time) and cached; the same numbers, each solve "
            "faster. off: CasADi's virtual machine; c: compiled, or an error without a compiler",
    "off": "off: MPC's solvers evaluate their CasADi functions in CasADi's virtual machine. Not auto here: "
           "each tissue cell is a new problem structure (rho of Eq. 25 follows the truth), which would be "
           "compiled again; c or auto: compiled C where a compiler is found (the same numbers)",
}
"""--codegen's help by its default: ``"auto"`` for sweeps over noise at one tissue, whose MPC runs share
one problem structure; ``"off"`` for ``mismatch``, whose every cell is a new one."""


def add_sweep_options(p, *, default_out: str, default_seeds: int, default_codegen: str = "auto") -> None:
    """--controllers, --seeds, --seed, --backend, --out, --workers, --scheduler, --seeds-per-task,
    --codegen, --max-runs, --no-progress."""
    p.add_argument("--controllers", metavar="SPECS",
                   help="comma-separated controller specs (default: " + ",".join(DEFAULT_CONTROLLERS)
                   + "); a variant takes options after @: mpc@applied_horizon=0.01@prediction_horizon=2, "
                   "named by @label=NAME (default: the text as written), @model=truth for the plant's tissue")
    p.add_argument("--seeds", type=positive_int, default=default_seeds,
                   help=f"how many noise seeds per controller and condition (default {default_seeds})")
    p.add_argument("--seed", type=natural, default=0,
                   help="the first noise seed: the sweep runs seeds SEED..SEED+SEEDS-1 (default 0)")
    p.add_argument("--backend", default="ode", help="ode | mujoco (default ode)")
    p.add_argument("--out", type=Path, default=Path(default_out),
                   help=f"output folder; holds the result store, so the same command resumes (default {default_out})")
    p.add_argument("--workers", type=positive_int, help="local worker processes (default: os.cpu_count())")
    p.add_argument("--scheduler", help="run on a dask.distributed scheduler at this address (tcp://HOST:PORT; "
                                       'needs pip install "graspsim[dask]")')
    p.add_argument("--seeds-per-task", type=positive_int,
                   help="seeds per task (default: sized to about 3 s of work per task)")
    from graspsim.controllers.optimal.codegen import SETTINGS

    p.add_argument("--codegen", choices=SETTINGS, default=default_codegen,
                   help=f"{CODEGEN_HELP[default_codegen]} (default {default_codegen})")
    add_time_limit_option(p)
    add_max_runs_option(p)
    p.add_argument("--no-progress", action="store_true", help="no progress bar on stderr")


def add_time_limit_option(p, default: float | None = None) -> None:
    shown = "none" if default is None else f"{default:g}"
    p.add_argument("--time-limit", type=positive_float, default=default, metavar="SECONDS",
                   help="wall seconds a run may take; a run over it is recorded as failed (status time_limit) "
                        f"and the others go on (default {shown})")


def failure_status(tables, out=None) -> int:
    """1 (and one line per failed run on stderr) if a controller misbehaved in some run of ``tables``
    (:data:`graspsim.experiments.runs.FAILURES`: raised, returned NaN or a wrong shape, ran over its
    time limit), else 0. The other runs are complete and written."""
    from graspsim.experiments.runs import FAILURES

    failed = [r for rows in tables for r in rows if r["status"] in FAILURES]
    if not failed:
        return 0
    print(f"graspsim: {len(failed)} run(s) failed; the other runs are complete"
          + (f" and written to {out}" if out is not None else "") + ":", file=sys.stderr)
    for r in failed[:20]:
        print(f"  {r['controller']} at ({r['input_noise']:g} %, {r['output_noise']:g} %) seed {r['seed']}: "
              f"{r['status']}: {r['message']}", file=sys.stderr)
    if len(failed) > 20:
        print(f"  ... and {len(failed) - 20} more", file=sys.stderr)
    return 1


def seed_range(args) -> tuple[int, ...]:
    """The seeds of ``--seed`` and ``--seeds``: SEED, SEED+1, ..., SEED+SEEDS-1."""
    return tuple(range(args.seed, args.seed + args.seeds))


def check_size(n_runs: int, args) -> None:
    """Refuse a sweep of more than ``--max-runs`` runs (call it before building the sweep)."""
    if n_runs > args.max_runs:
        raise ConfigError("sweep size", f"{n_runs} runs", f"allowed: at most --max-runs {args.max_runs} runs "
                                                          f"(give --max-runs {n_runs} to run this sweep)")


def controllers_from_args(args, default=DEFAULT_CONTROLLERS, scenario=None):
    """The controller specs of ``--controllers`` (a spec list, :mod:`graspsim.experiments.grammar`),
    or ``default``.

    The ``[controller.NAME]`` tables of ``--config`` apply to every spec of that name; with
    ``scenario`` each spec is also checked against it (:func:`check_controllers`), before any run.
    """
    from graspsim.commands.config_file import controller_tables
    from graspsim.experiments.grammar import parse_controllers
    from graspsim.experiments.specs import check_controllers

    specs = parse_controllers(args.controllers if args.controllers is not None else list(default), default,
                              base=controller_tables(args))
    if scenario is not None:
        check_controllers(specs, "--controllers", scenario)
    return specs


def check_backend(name: str) -> str:
    from graspsim.plants import BACKENDS

    if name not in BACKENDS:
        raise ConfigError("--backend", name, "allowed: one of " + ", ".join(BACKENDS))
    return name


def executor_from_args(args):
    from graspsim.experiments.executors import make_executor

    return make_executor(workers=args.workers, scheduler=args.scheduler)


def open_sweep(args, config: dict):
    """Check ``--out`` and open its store for ``config`` (refused if it holds another)."""
    from graspsim.commands.outputs import check_output_dir
    from graspsim.experiments.outputs import open_store

    check_output_dir(args.out)
    return open_store(args.out, config)


def duration(seconds: float) -> str:
    """A rough duration in words: ``"under a minute"``, ``"about 12 min"``, ``"about 3.5 h"``."""
    if seconds < 60:
        return "under a minute"
    if seconds < 3600:
        return f"about {seconds / 60:.0f} min"
    return f"about {seconds / 3600:.2g} h"


def plan_line(description: str, n_runs: int, n_done: int, cpu_s: float, workers: int) -> str:
    """The one line a sweep prints before its work."""
    todo = n_runs - n_done
    line = f"{description}: {n_runs} runs"
    if n_done:
        line += f", {n_done} in the store, {todo} to run"
    if todo:
        line += f"; estimated {duration(cpu_s)} of CPU, {duration(cpu_s / max(workers, 1))} on {workers} " \
                f"worker{'s' if workers != 1 else ''} (rough)"
    return line


def print_plan(description: str, n_runs: int, n_done: int, cpu_s: float, workers: int) -> None:
    print(plan_line(description, n_runs, n_done, cpu_s, workers), file=sys.stderr, flush=True)


def run_sweep(args, plans, config: dict, description: str):
    """Check the size, open ``--out``'s store for ``config``, print the plan, run ``plans`` there;
    return (report, [table per plan])."""
    from dataclasses import replace

    plans = [replace(p, time_limit=args.time_limit) if getattr(args, "time_limit", None) else p for p in plans]
    keys = {k for p in plans for k in p.keys()}
    check_size(len(keys), args)
    with codegen_setting(getattr(args, "codegen", None)):
        return _run_sweep(args, plans, keys, config, description)


@contextmanager
def codegen_setting(value: str | None):
    """``$GRASPSIM_CODEGEN`` = ``value`` within the block, for this process and the workers it starts
    (:data:`graspsim.controllers.optimal.codegen.ENV`), then as it was; None leaves it alone."""
    from graspsim.controllers.optimal.codegen import ENV
    from graspsim.environ import environ

    with environ({} if value is None else {ENV: value}):
        yield


def _run_sweep(args, plans, keys, config: dict, description: str):
    from graspsim.experiments.plan import estimated_seconds
    from graspsim.experiments.sweep import execute, table

    store = open_sweep(args, config)
    try:
        executor = executor_from_args(args)
    except BaseException:
        store.close()
        raise
    try:
        from graspsim.experiments.runs import FAILURES

        n_done = len(store.done_keys(retry=FAILURES) & keys)
        cpu = estimated_seconds(plans) * (len(keys) - n_done) / max(len(keys), 1)
        print_plan(description, len(keys), n_done, cpu, executor.describe().get("workers", 1))
        report = execute(plans, store, executor, progress=not args.no_progress, description=description)
        return report, [table(p, store) for p in plans]
    finally:
        executor.close()
        store.close()
