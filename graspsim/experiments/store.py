"""The result store of a sweep: one SQLite file, one row per controller x condition x seed.

Each row is keyed by :func:`run_key`, a hash of the run's full configuration
(the scenario with its noise levels and seed, the controller and its options,
the backend and its options, the code version), so rows of different
configurations can never be mistaken for one another. The store also holds the
configuration of the sweep that owns it (``meta``): opening it for another
configuration is refused with a :class:`~graspsim.errors.ConfigError`, never
silently mixed or overwritten.

Rows are written by the parent process only, one transaction per finished task
(SQLite in WAL mode: a process killed at any instant leaves every committed row
intact and no partial one), so a sweep killed mid-way and started again skips
exactly the rows that were committed.
"""

from __future__ import annotations

import hashlib
import json
import math
import sqlite3
from pathlib import Path
from typing import Any, Iterable, Mapping, Sequence

from graspsim.errors import ConfigError

STORE_NAME = "store.sqlite"
"""File name of the store inside a sweep's output folder."""

COST_PARTS = ("total", "position", "velocity", "control")
CONVENTIONS = ("measured", "true")

RECORD_FIELDS: tuple[tuple[str, str], ...] = (
    ("key", "TEXT PRIMARY KEY"),
    ("controller", "TEXT NOT NULL"),
    ("input_noise", "REAL NOT NULL"),
    ("output_noise", "REAL NOT NULL"),
    ("seed", "INTEGER NOT NULL"),
    ("status", "TEXT NOT NULL"),
    *((f"J_{conv}" if part == "total" else f"J_{conv}_{part}", "REAL") for conv in CONVENTIONS for part in COST_PARTS),
    ("peak_force_N", "REAL"),
    ("time_above_s", "REAL"),
    ("wall_time_s", "REAL"),
    ("cpu_time_s", "REAL"),
    ("n_solves", "INTEGER"),
    ("solve_median_s", "REAL"),
    ("solve_max_s", "REAL"),
    ("message", "TEXT"),
)
"""Columns of a result row, in order: identity, status, J and its parts under both
state conventions (Eq. 4; ``measured`` is the paper's), the safety figures (the peak tissue
force and the time above the damage threshold), run wall and CPU times and solver wall times."""

FIELD_NAMES = tuple(name for name, _ in RECORD_FIELDS)


def cost_field(convention: str, part: str = "total") -> str:
    """Column name of one part of J under one state convention."""
    return f"J_{convention}" if part == "total" else f"J_{convention}_{part}"


def canonical_json(obj: Any) -> str:
    """JSON with sorted keys and no whitespace: the text that is hashed."""
    return json.dumps(obj, sort_keys=True, separators=(",", ":"), default=_plain)


def config_hash(obj: Any) -> str:
    """SHA-256 (hex, 32 digits) of :func:`canonical_json` of ``obj``."""
    return hashlib.sha256(canonical_json(obj).encode()).hexdigest()[:32]


def run_key(*, scenario: Mapping, controller: Mapping, backend: str, plant_options: Mapping, version: str) -> str:
    """The key of one run: a hash of everything that determines its numbers."""
    return config_hash(
        {
            "scenario": scenario,
            "controller": controller,
            "backend": backend,
            "plant_options": plant_options,
            "version": version,
        }
    )


def _plain(obj):
    import numpy as np

    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, (tuple, set)):
        return list(obj)
    if isinstance(obj, Path):
        return str(obj)
    raise TypeError(f"not JSON-serialisable: {type(obj).__name__}")


def _differences(a: Any, b: Any, prefix: str = "") -> list[str]:
    """Dotted paths at which two JSON-like values differ (for a readable refusal)."""
    if isinstance(a, dict) and isinstance(b, dict):
        out: list[str] = []
        for k in sorted(set(a) | set(b)):
            out += _differences(a.get(k), b.get(k), f"{prefix}.{k}" if prefix else str(k))
        return out
    return [] if a == b else [prefix or "(root)"]


SQLITE_HEADER = b"SQLite format 3\x00"
"""The first 16 bytes of every SQLite 3 database file."""


def _foreign(path: Path, field: str, why: str) -> ConfigError:
    return ConfigError(
        field, str(path),
        f"allowed: a folder whose {path.name} is a graspsim result store, or has none; this file {why}. "
        f"It was left untouched: move or delete it, or choose another {field}",
    )


def check_store_file(path: str | Path, *, field: str = "--out") -> None:
    """Refuse, without writing to it, a file at ``path`` that is not a graspsim result store.

    A missing or empty file is a new store. Anything else must be an intact SQLite
    database (header and ``PRAGMA quick_check``) whose ``runs`` table has this
    version's columns and whose ``meta`` holds a configuration (or, for a store
    killed while it was being created, no configuration and no rows). Read
    through a read-only connection: the file is never modified.

    Raises:
        ConfigError: ``field`` names the file, what is wrong with it and what to do.
    """
    path = Path(path)
    if not path.exists():
        return
    if not path.is_file():
        raise _foreign(path, field, "is not a file")
    try:
        with open(path, "rb") as f:
            head = f.read(len(SQLITE_HEADER))
    except OSError as exc:
        raise _foreign(path, field, f"cannot be read ({exc.strerror})") from None
    if not head:
        return  # created but never written (killed at once): nothing to keep
    if head != SQLITE_HEADER:
        raise _foreign(path, field, "is not an SQLite database")
    # read-only; with no write-ahead log beside it the file holds everything, and "immutable"
    # reads it without creating the -shm/-wal files a WAL database would otherwise get
    wal = path.with_name(path.name + "-wal")
    mode = "mode=ro" if wal.exists() else "mode=ro&immutable=1"
    try:
        db = sqlite3.connect(f"{path.resolve().as_uri()}?{mode}", uri=True, timeout=30.0)
    except sqlite3.Error as exc:
        raise _foreign(path, field, f"cannot be opened as an SQLite database ({exc})") from None
    try:
        check = db.execute("PRAGMA quick_check").fetchone()
        if check is None or check[0] != "ok":
            detail = " ".join(str(check[0]).split()) if check else "no answer"  # one line
            raise _foreign(path, field, f"is a damaged SQLite database ({detail[:200]})")
        tables = {n for (n,) in db.execute("SELECT name FROM sqlite_master WHERE type = 'table'")}
        if not {"meta", "runs"} <= tables:
            shown = ", ".join(sorted(tables)) or "none"
            raise _foreign(path, field, f"is an SQLite database but not a graspsim result store (its tables: {shown})")
        columns = tuple(r[1] for r in db.execute("PRAGMA table_info(runs)"))
        if columns != FIELD_NAMES:
            raise _foreign(path, field, "is a result store of another layout (its runs table has other columns; "
                                        "written by another graspsim version?)")
        if tuple(r[1] for r in db.execute("PRAGMA table_info(meta)")) != ("name", "value"):
            raise _foreign(path, field, "is a result store of another layout (its meta table has other columns)")
        meta = {n for (n,) in db.execute("SELECT name FROM meta")}
        if "config" not in meta and db.execute("SELECT COUNT(*) FROM runs").fetchone()[0] > 0:
            raise _foreign(path, field, "holds result rows but no configuration")
    except sqlite3.DatabaseError as exc:
        raise _foreign(path, field, f"is a damaged SQLite database ({' '.join(str(exc).split())[:200]})") from None
    finally:
        db.close()


class ResultStore:
    """SQLite store of result rows for one sweep configuration.

    Args:
        path: the SQLite file (created if absent).
        config: the sweep's configuration, JSON-like. A store that already holds
            another configuration is refused.
        field: option name used in the refusal message (``--out``).
    """

    def __init__(self, path: str | Path, config: Mapping, *, field: str = "--out") -> None:
        self.path = Path(path)
        self.config = json.loads(canonical_json(config))
        self.config_hash = config_hash(self.config)
        check_store_file(self.path, field=field)  # a foreign or damaged file is refused, never touched
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._db = sqlite3.connect(self.path, timeout=30.0)
        self._db.execute("PRAGMA journal_mode=WAL")
        self._db.execute("PRAGMA synchronous=NORMAL")
        cols = ", ".join(f"{n} {t}" for n, t in RECORD_FIELDS)
        with self._db:
            self._db.execute("CREATE TABLE IF NOT EXISTS meta (name TEXT PRIMARY KEY, value TEXT NOT NULL)")
            self._db.execute(f"CREATE TABLE IF NOT EXISTS runs ({cols})")
            row = self._db.execute("SELECT value FROM meta WHERE name = 'config'").fetchone()
            if row is None:
                self._db.execute("INSERT INTO meta VALUES ('config', ?)", (canonical_json(self.config),))
                self._db.execute("INSERT INTO meta VALUES ('config_hash', ?)", (self.config_hash,))
        if row is not None:
            held = json.loads(row[0])
            if config_hash(held) != self.config_hash:
                self.close()
                diff = _differences(held, self.config)
                shown = ", ".join(diff[:6]) + (f" and {len(diff) - 6} more" if len(diff) > 6 else "")
                raise ConfigError(
                    field,
                    str(self.path.parent),
                    f"allowed: a new folder, or this one with the configuration it already holds "
                    f"(this folder holds results of another configuration, differing in: {shown}); "
                    f"choose another {field} or delete the folder",
                )

    # -- writing -------------------------------------------------------------------------
    def add(self, records: Iterable[Mapping[str, Any]]) -> int:
        """Insert (or replace) result rows in one transaction; returns how many."""
        rows = [tuple(_sql_value(r.get(n)) for n in FIELD_NAMES) for r in records]
        marks = ", ".join("?" for _ in FIELD_NAMES)
        with self._db:
            self._db.executemany(f"INSERT OR REPLACE INTO runs VALUES ({marks})", rows)
        return len(rows)

    # -- reading -------------------------------------------------------------------------
    def done_keys(self, retry: Sequence[str] = ()) -> set[str]:
        """Keys of every row already stored, but for rows whose status is in ``retry``."""
        if not retry:
            return {k for (k,) in self._db.execute("SELECT key FROM runs")}
        marks = ", ".join("?" for _ in retry)
        return {k for (k,) in self._db.execute(f"SELECT key FROM runs WHERE status NOT IN ({marks})", tuple(retry))}

    def count(self) -> int:
        return int(self._db.execute("SELECT COUNT(*) FROM runs").fetchone()[0])

    def rows(self, keys: Iterable[str]) -> list[dict[str, Any]]:
        """The rows of ``keys``, in that order; a missing key raises KeyError."""
        keys = list(keys)
        found: dict[str, dict[str, Any]] = {}
        for i in range(0, len(keys), 500):
            chunk = keys[i : i + 500]
            q = f"SELECT * FROM runs WHERE key IN ({', '.join('?' for _ in chunk)})"
            for row in self._db.execute(q, chunk):
                rec = {n: _py_value(n, v) for n, v in zip(FIELD_NAMES, row)}
                found[rec["key"]] = rec
        missing = [k for k in keys if k not in found]
        if missing:
            raise KeyError(f"{len(missing)} runs are not in the store (first: {missing[0]})")
        return [found[k] for k in keys]

    def close(self) -> None:
        try:
            self._db.close()
        except sqlite3.Error:  # pragma: no cover
            pass

    def __enter__(self) -> "ResultStore":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def _sql_value(v):
    import numpy as np

    if isinstance(v, np.generic):
        v = v.item()
    if isinstance(v, float) and math.isnan(v):
        return None
    return v


_COST_COLUMNS = {n for n, t in RECORD_FIELDS if n.startswith("J_")}


def _py_value(name: str, v):
    # SQLite stores +inf as a REAL; a NULL cost is a NaN (never written for a finished run).
    if name in _COST_COLUMNS and v is None:
        return math.nan
    return v


CSV_FIELDS = (
    tuple(n for n in FIELD_NAMES
          if n not in ("key", "wall_time_s", "cpu_time_s", "n_solves", "solve_median_s", "solve_max_s", "message"))
    + ("key",)
)
"""Columns of results.csv: deterministic ones only (no wall times), so the same
configuration always writes the same file, byte for byte."""


def write_csv(path: str | Path, rows: Iterable[Mapping[str, Any]], fields: Sequence[str] = CSV_FIELDS) -> None:
    """One line per row; floats as their shortest round-trip repr (exact), inf as ``inf``."""
    import csv

    with open(path, "w", newline="") as f:
        w = csv.writer(f, lineterminator="\n")
        w.writerow(fields)
        for r in rows:
            w.writerow([repr(float(r[n])) if isinstance(r[n], float) else r[n] for n in fields])
