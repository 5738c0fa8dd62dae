"""``--set KEY=VALUE`` and ``--list-options``: a controller's options on the command line."""

from __future__ import annotations

import argparse

from graspsim.errors import ConfigError


def add_set_option(p: argparse.ArgumentParser, what: str = "the chosen controller") -> None:
    """--set KEY=VALUE (repeatable) and --list-options."""
    p.add_argument("--set", dest="set_options", action="append", default=[], metavar="KEY=VALUE",
                   help=f"an option of {what}, repeatable: applied_horizon=0.01, kp=700, ekf.position_std=1e-4, "
                        "input_limit=none, terminal_weights=1,0.1 (--list-options shows them)")
    p.add_argument("--list-options", action="store_true", help="list the options of the controller and exit")

def set_options(args: argparse.Namespace) -> dict[str, str]:
    """``--set KEY=VALUE`` pairs as {KEY: VALUE text}; a pair without ``=`` is refused."""
    out: dict[str, str] = {}
    for item in getattr(args, "set_options", None) or []:
        key, eq, value = item.partition("=")
        if not eq or not key.strip():
            raise ConfigError("--set", item, "allowed: KEY=VALUE, e.g. applied_horizon=0.01")
        out[key.strip()] = value
    return out

def print_options(name: str) -> None:
    """The options of controller ``name``, one a line (``--list-options``)."""
    from graspsim.controllers.core.options import describe

    lines = describe(name)
    print(f"options of {name} (--set KEY=VALUE, [controller.{name}] in --config):")
    print("\n".join("  " + ln for ln in lines) if lines else "  (none)")
