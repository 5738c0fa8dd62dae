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

COMMANDS = ("run", "crosscheck", "tune_pid", "reproduce", "map", "mismatch", "mpc_study", "bench", "view", "identify")


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # one line, exit 2 (argparse's own contract)
        self.exit(2, f"graspsim: error: {message}\n")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="graspsim", description=__doc__.splitlines()[0])
    from graspsim import __version__

    parser.add_argument("--version", action="version", version=f"graspsim {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)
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
