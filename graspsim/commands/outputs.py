"""Output folders: checked before any work, written atomically, JSON as the project writes it.

``--out`` is a folder in every command; a command writes its named files into it
(``results.json``, ``bench.json``...).
"""

from __future__ import annotations

import json
import os
import shutil
import tempfile
from contextlib import contextmanager
from pathlib import Path

from graspsim.errors import ConfigError

FILE_SUFFIXES = (".json",)
"""Suffixes of the file a command writes into ``--out``: :func:`check_output_folder` refuses an ``--out``
that does not exist yet and ends so (the name of the file, not of its folder)."""


def check_output_dir(path: Path) -> Path:
    """Refuse an output folder that cannot be created or written."""
    path = Path(path)
    parent = path if path.exists() else path.parent
    while not parent.exists() and parent != parent.parent:
        parent = parent.parent
    if path.exists() and not path.is_dir():
        raise ConfigError("--out", str(path), "allowed: a folder (this is a file); a command writes its files into it")
    try:  # the only reliable test (root passes os.access everywhere): make and remove a folder
        probe = tempfile.mkdtemp(prefix=".graspsim-probe.", dir=parent)
        os.rmdir(probe)
    except OSError as exc:
        raise ConfigError("--out", str(path), f"allowed: a folder that can be written ({exc.strerror})") from None
    return path

def check_output_folder(path: Path, name: str) -> Path:
    """:func:`check_output_dir` for a command that writes the file ``name`` into ``--out``; an ``--out``
    that names a file (``docs/bench.json``) is refused, naming the folder to give instead."""
    path = Path(path)
    if not path.exists() and path.suffix.lower() in FILE_SUFFIXES:
        raise ConfigError("--out", str(path), f"allowed: a folder, into which the command writes {name} "
                                              f"(e.g. --out {path.parent})")
    return check_output_dir(path)


@contextmanager
def atomic_dir(path: Path):
    """Yield a temporary folder beside ``path``; move its files into ``path`` only on success."""
    path = check_output_dir(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{path.name}.", dir=path.parent))
    try:
        yield tmp
        path.mkdir(parents=True, exist_ok=True)
        for item in tmp.iterdir():
            os.replace(item, path / item.name)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def print_json_result(result, out: Path | None, name: str) -> None:
    """Print ``result`` as JSON and, if the folder ``out`` is given, write the same text to
    ``out/name`` atomically."""
    text = json.dumps(result, indent=2, default=_jsonable)
    print(text)
    if out is not None:
        with atomic_dir(out) as tmp:
            (tmp / name).write_text(text + "\n")


def write_json(path: Path, obj) -> None:
    Path(path).write_text(json.dumps(obj, indent=2, sort_keys=True, default=_jsonable) + "\n")

def _jsonable(obj):
    import numpy as np

    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, Path):
        return str(obj)
    raise TypeError(f"not JSON-serialisable: {type(obj).__name__}")
