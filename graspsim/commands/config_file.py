"""The ``--config`` TOML file: reading it, its table names, and its ``[controller.NAME]`` tables."""

from __future__ import annotations

import argparse
import tomllib
from pathlib import Path

from graspsim.errors import ConfigError

MODEL_TABLE = "model"
"""The ``--config`` table of the controllers' model: ``[model.tissue]``."""

PLANT_TABLE = "plant"
"""The ``--config`` table of the plant: ``[plant.tissue]`` with ``model = NAME`` and its parameters."""

CONTROLLER_TABLE = "controller"
"""The ``--config`` table of controller options: ``[controller.mpc]``, ``[controller.mpc.ekf]``..."""

def load_config(path: Path) -> dict:
    """The ``--config`` TOML file as a dict, or ConfigError naming the file."""
    try:
        return tomllib.loads(Path(path).read_text())
    except OSError as exc:
        raise ConfigError("--config", str(path), f"allowed: a readable TOML file ({exc.strerror})") from None
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise ConfigError("--config", str(path), f"allowed: valid TOML ({exc})") from None

def controller_tables(args: argparse.Namespace) -> dict[str, dict]:
    """The validated options of each ``[controller.NAME]`` table of ``--config`` (typed, dotted names)."""
    if getattr(args, "config", None) is None:
        return {}
    from graspsim.controllers.core.base import controller_class
    from graspsim.controllers.core.options import flatten, parse

    data = load_config(args.config).get(CONTROLLER_TABLE, {})
    if not isinstance(data, dict):
        raise ConfigError(f"--config [{CONTROLLER_TABLE}]", data, "allowed: tables [controller.NAME] of options")
    out = {}
    for name, table in data.items():
        controller_class(name, f"--config [{CONTROLLER_TABLE}.NAME]")
        if not isinstance(table, dict):
            raise ConfigError(f"--config [{CONTROLLER_TABLE}]", name, "allowed: a table [controller.NAME] of options")
        out[name] = parse(name, flatten(table), where=f"--config [{CONTROLLER_TABLE}.{name}]", text=False)
    return out
