"""The ``graspsim`` command line: parse, validate, call the library, write files.

Each subcommand lives in :mod:`graspsim.commands` as a module with
``add_parser(subparsers)`` and ``main(args) -> int``. Bad input exits with code 2
and one line naming the option, the bad value and what is allowed; no
traceback, and nothing half-written (outputs go to a temporary folder that is
renamed into place only when complete).
"""

from __future__ import annotations

import argparse
import importlib
import sys

from graspsim.errors import ConfigError, GraspsimError

COMMANDS = ("run", "controllers", "benchmark", "crosscheck", "tune_pid", "reproduce", "map", "mismatch",
            "mpc_study", "bench", "view", "identify", "train")


EXAMPLES = """examples:
  graspsim run --controller fldb --input-noise 5 --output-noise 5 --json
  graspsim map --input-noise 0:10:6 --output-noise 0:10:6 --seeds 10 --out out/map
  graspsim <command> --help

One grammar for every command: --out is a folder, --controllers a comma-separated list of specs
(NAME@KEY=VALUE...), --seed the first seed and --seeds how many, and a list of values is a,b,c or
START:STOP:COUNT (graspsim.experiments.grammar). A command that runs one condition takes one
noise level; a sweep (map) takes a list."""


class _Parser(argparse.ArgumentParser):
    """argparse with whole option names only (no abbreviations), help texts as written, and bad
    input as one line with exit code 2."""

    def __init__(self, *args, **kwargs) -> None:
        kwargs.setdefault("allow_abbrev", False)
        kwargs.setdefault("formatter_class", argparse.RawDescriptionHelpFormatter)
        super().__init__(*args, **kwargs)

    def error(self, message: str) -> None:  # one line, exit 2 (argparse's own contract)
        self.exit(2, f"graspsim: error: {message}\n")


def build_parser() -> argparse.ArgumentParser:
    """The ``graspsim`` parser with every subcommand (for the docs: sphinx-argparse's ``:func:``)."""
    parser = _Parser(prog="graspsim", description=__doc__.split("\n\n", 1)[0], epilog=EXAMPLES)
    from graspsim import __version__

    parser.add_argument("--version", action="version", version=f"graspsim {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser, metavar="COMMAND")
    for name in COMMANDS:
        module = importlib.import_module(f"graspsim.commands.{name}")
        p = module.add_parser(sub)
        p.set_defaults(_main=module.main)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args._main(args) or 0)
    except ConfigError as exc:
        print(f"graspsim: error: {exc}", file=sys.stderr)
        return 2
    except GraspsimError as exc:
        print(f"graspsim: error: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("graspsim: interrupted; finished work is kept (run the same command to resume)", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
