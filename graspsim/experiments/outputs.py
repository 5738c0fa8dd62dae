"""A sweep's output folder: its result store, its provenance, and the refusal of a foreign folder.

Layout of ``--out DIR``::

    DIR/store.sqlite     every finished run (kept across kills; resumes the sweep)
    DIR/results.csv      one row per controller x condition x seed (written at the end)
    DIR/results.json     configuration, conventions, seeds, versions, summaries
    DIR/*.png            figures

The store lives in the folder from the first finished task on; the other
files are written to a temporary folder and moved in only when complete.
"""

from __future__ import annotations

import platform
import sys
from pathlib import Path
from typing import Any, Mapping

from graspsim.errors import ConfigError
from graspsim.experiments.store import STORE_NAME, ResultStore


def versions() -> dict[str, str]:
    """Versions of Python and of every package that can change a number."""
    out = {"python": sys.version.split()[0], "platform": platform.platform()}
    from graspsim import __version__

    out["graspsim"] = __version__
    import importlib.metadata as md

    # read from the installed metadata: no package is imported for it (rerun stays in viz)
    for pkg in ("numpy", "scipy", "numba", "casadi", "mujoco", "dm-control", "dask", "distributed", "rerun-sdk"):
        try:
            out[pkg] = md.version(pkg)
        except md.PackageNotFoundError:  # pragma: no cover
            out[pkg] = "not installed"
    return out


def open_store(out: str | Path, config: Mapping[str, Any]) -> ResultStore:
    """The store of ``out`` for ``config``: created, or resumed if it holds the same configuration.

    Raises:
        ConfigError: ``out`` is a file, or a non-empty folder that is not a sweep
            of this configuration (another configuration's store, or other files).
    """
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise ConfigError("--out", str(out), "allowed: a folder (this is a file)")
    db = out / STORE_NAME
    if out.exists() and not db.exists() and any(p for p in out.iterdir() if not p.name.startswith(".")):
        raise ConfigError(
            "--out", str(out),
            f"allowed: a new or empty folder, or a sweep folder (with {STORE_NAME}); this one holds other files",
        )
    return ResultStore(db, config)
