"""One digest of the source that computes a run: the key of result stores and of numba's cache.

A stored result or a compiled loop is valid only for the source that made it. Both are keyed
by :func:`digest`, a sha256 over :func:`source_files`:

* every ``.py`` file of the ``graspsim`` package, walked recursively, except the parts that
  never change a run's numbers (:data:`NOT_NUMBERS`: the command line, the speed benchmark, the
  benchmark suite, the figures, the analysis of finished results, and the digest and cache
  machinery itself);
* the experiment modules that define what a run is and what its record holds
  (:data:`RUN_DEFINING`), although they live beside the analysis;
* every ``.py`` file of ``graspsim.controllers``, walked recursively (its subpackages
  ``core``, ``feedback``, ``estimation``, ``optimal``, ``mpc``);
* the MJCF model of the jaw.

Each file enters as its path relative to its package root (``graspsim/plants/ode.py``,
``graspsim/controllers/mpc/nominal.py``) followed by its bytes, so two files of the same name in
different folders never collide, and a checkout and an installed wheel give the same digest.
"""

from __future__ import annotations

import hashlib
import importlib.util
from functools import lru_cache
from pathlib import Path

NOT_NUMBERS = ("cli.py", "__main__.py", "sourcedigest.py", "jitcache.py", "commands", "bench", "benchmark", "viz",
               "experiments", "report", "envs", "learning", "verification.py")
"""Files and folders of ``graspsim/`` that never change a run's numbers (top-level names): the command line,
the speed benchmark, the benchmark suite's tasks and scorecard (a run's key holds its whole scenario and its
task's name and version), figures and recordings, the docs' renderer, the Gymnasium environment and
the training of policies (a policy's run is keyed by its file's bytes), the test oracles, and the
experiments but for
:data:`RUN_DEFINING`."""

RUN_DEFINING = ("experiments/specs.py", "experiments/plan.py", "experiments/runs.py", "experiments/store.py")
"""Modules under a :data:`NOT_NUMBERS` folder that decide a run or its stored record."""


def _package_dir(name: str) -> Path:
    spec = importlib.util.find_spec(name)
    if spec is None or spec.origin is None:  # pragma: no cover - a broken install
        raise ImportError(f"cannot find the package {name}")
    return Path(spec.origin).resolve().parent


@lru_cache(maxsize=1)
def roots() -> tuple[tuple[str, Path], ...]:
    """(prefix, folder) of each tree of source: graspsim's own, and graspsim.controllers (which a
    checkout keeps outside ``graspsim/``)."""
    return (("graspsim", _package_dir("graspsim")), ("graspsim/controllers", _package_dir("graspsim.controllers")))


def _counts(rel: Path) -> bool:
    """Whether the file at ``rel`` (relative to ``graspsim/``) may change a run's numbers."""
    return rel.as_posix() in RUN_DEFINING or rel.parts[0] not in NOT_NUMBERS


def tree_files(prefix: str, root: Path, keep=lambda rel: True, *, pattern: str = "*.py",
               skip: tuple[Path, ...] = ()) -> list[tuple[str, Path]]:
    """(``prefix/relative path``, path) of every ``pattern`` file under ``root``, recursively, that
    ``keep(relative path)`` accepts; none under ``skip`` folders or ``__pycache__``."""
    out = []
    for f in root.rglob(pattern):
        rel = f.relative_to(root)
        if "__pycache__" in rel.parts or any(d in f.parents for d in skip) or not keep(rel):
            continue
        out.append((f"{prefix}/{rel.as_posix()}", f))
    return out


@lru_cache(maxsize=1)
def source_files() -> tuple[tuple[str, Path], ...]:
    """(relative name, path) of every file of the digest, sorted by name."""
    (gname, groot), (cname, croot) = roots()
    out = tree_files(gname, groot, _counts, skip=(croot,))
    out += tree_files(cname, croot)
    out += tree_files("graspsim/mjcf", _package_dir("graspsim.mjcf"), pattern="*.xml")
    return tuple(sorted(out))


def in_digest(path: str | Path) -> bool:
    """Whether the file at ``path`` is one of :func:`source_files`."""
    path = Path(path).resolve()
    return any(f == path for _, f in source_files())


def digest_of(files, salt: str = "") -> str:
    """sha256 (hex) of ``salt`` and each (name, path) of ``files``: the name, a NUL, the bytes."""
    h = hashlib.sha256(salt.encode())
    for name, f in files:
        h.update(name.encode())
        h.update(b"\0")
        h.update(Path(f).read_bytes())
    return h.hexdigest()


@lru_cache(maxsize=None)
def digest(salt: str = "") -> str:
    """The digest of :func:`source_files` (:func:`digest_of`), salted by ``salt``."""
    return digest_of(source_files(), salt)
