"""Bad input tried as a new user would: exit 2, one line naming the value and what is allowed, nothing written."""

from __future__ import annotations

import sqlite3
import subprocess
import sys

import pytest

from graspsim import footprint
from graspsim.controllers import make
from graspsim.errors import ConfigError
from graspsim.experiments.store import STORE_NAME, ResultStore
from graspsim.presets import Scenario
from graspsim.runner import run


def _cli(argv, cwd):
    proc = subprocess.run([sys.executable, "-m", "graspsim", *argv], capture_output=True, text=True, cwd=cwd,
                          timeout=300)
    lines = [ln for ln in proc.stderr.splitlines() if ln.strip()]
    return proc, lines


def _one_line_exit_2(proc, lines):
    assert proc.returncode == 2, proc.stderr
    assert len(lines) == 1, proc.stderr  # no traceback, no numpy warning
    assert lines[0].startswith("graspsim: error: ")
    assert proc.stdout == ""


# -- a run that cannot fit in memory ---------------------------------------------------------------


def test_a_run_too_large_for_memory_is_refused_with_its_size(tmp_path):
    """20 s at 1 ns is 2e10 samples, 5.12 TB at 256 B each: refused before any array is made."""
    out = tmp_path / "run"
    proc, lines = _cli(["run", "--sample-period", "1e-9", "--out", str(out)], tmp_path)
    _one_line_exit_2(proc, lines)
    assert "sample_period: got 1e-09" in lines[0] and "2e+10 samples" in lines[0]
    assert "need about 5.12 TB" in lines[0] and "available" in lines[0]
    assert not out.exists() and list(tmp_path.iterdir()) == []


def test_the_runner_refuses_before_allocating(monkeypatch):
    """The library refuses too (any caller, any command), by the same estimate."""
    sc = Scenario()  # 200 000 samples: 51.2 MB
    assert footprint.run_bytes(sc.n_samples) == 200_000 * footprint.BYTES_PER_SAMPLE
    footprint.check_run_fits(sc, available=51_200_000)  # exactly enough
    with pytest.raises(ConfigError, match=r"need about 51.2 MB .* 51.2 MB are available"):
        footprint.check_run_fits(sc, available=51_199_999)
    monkeypatch.setattr(footprint, "available_bytes", lambda: 10_000_000)
    with pytest.raises(ConfigError, match="sample_period: got 0.0001; allowed: a run that fits in memory"):
        run(make("feedforward"), sc)


def test_bytes_per_sample_bounds_what_a_run_holds():
    """The estimate bounds what a run really allocates per sample (tracemalloc).

    The slope of the peak between a 13-s and a 26-s run (fresh reference samples each) is the
    per-sample part, free of one-off costs; measured 220 B for feedforward (its table of
    Eq. 1 along the reference), 152 B for pid.
    """
    import tracemalloc

    from graspsim.reference import ReferenceSpec

    for name in ("feedforward", "pid"):
        run(make(name), Scenario(reference_spec=ReferenceSpec(t_final=11.0)))  # imports, compiled loop: outside
        peaks = []
        for t_final in (13.0, 26.0):
            sc = Scenario(reference_spec=ReferenceSpec(t_final=t_final + len(name) / 10)).with_noise(5.0, 5.0)
            tracemalloc.start()
            try:
                run(make(name), sc)
                peaks.append((sc.n_samples, tracemalloc.get_traced_memory()[1]))
            finally:
                tracemalloc.stop()
        (n1, p1), (n2, p2) = peaks
        per_sample = (p2 - p1) / (n2 - n1)
        # at least the 80 B a run keeps (t, x, y, u_cmd, u_applied, three noise streams)
        assert 80 < per_sample <= footprint.BYTES_PER_SAMPLE, (name, per_sample)


# -- noise levels beyond full scale ----------------------------------------------------------------


@pytest.mark.parametrize("argv, needle", [
    (["run", "--input-noise", "1e308"], "--input-noise: got '1e308'"),
    (["run", "--output-noise", "101"], "--output-noise: got '101'"),
    (["map", "--input-noise", "0:200:3"], "--input-noise: got '0:200:3'"),
])
def test_noise_beyond_full_scale_is_refused(argv, needle, tmp_path):
    out = tmp_path / "o"
    proc, lines = _cli([*argv, "--out", str(out)], tmp_path)
    _one_line_exit_2(proc, lines)
    assert needle in lines[0] and "[0, 100] % of full scale" in lines[0]
    assert "overflow" not in proc.stderr.lower()
    assert not out.exists()


# -- a store.sqlite that is not ours ---------------------------------------------------------------

MAP = ["map", "--input-noise", "0", "--output-noise", "0", "--seeds", "1", "--controllers", "feedforward",
       "--t-final", "2", "--hold-start", "0.5", "--hold-end", "1", "--ramp-down-end", "1.5", "--corner-width", "0.1",
       "--workers", "1", "--no-progress"]


def _garbage(path):
    path.write_bytes(b"these are not the results you are looking for\n" * 100)


def _foreign_sqlite(path):
    with sqlite3.connect(path) as db:
        db.execute("CREATE TABLE customers (id INTEGER, name TEXT)")
        db.execute("INSERT INTO customers VALUES (1, 'Ada')")
    db.close()


def _damaged_store(path):
    store = ResultStore(path, {"some": "config"})
    store.add([{"key": f"k{i}", "controller": "pid", "input_noise": 0.0, "output_noise": 0.0, "seed": i,
                "status": "ok", "message": "x" * 200} for i in range(200)])
    store.close()
    data = bytearray(path.read_bytes())
    assert len(data) > 3 * 4096
    data[4096 + 100: 3 * 4096] = b"\xff" * (2 * 4096 - 100)  # scribble over the table's pages
    path.write_bytes(bytes(data))


def _old_layout(path):
    with sqlite3.connect(path) as db:
        db.execute("CREATE TABLE meta (name TEXT PRIMARY KEY, value TEXT NOT NULL)")
        db.execute("CREATE TABLE runs (key TEXT PRIMARY KEY, controller TEXT, J REAL)")
        db.execute("INSERT INTO meta VALUES ('config', '{}')")
    db.close()


@pytest.mark.parametrize("make_file, why", [
    (_garbage, "is not an SQLite database"),
    (_foreign_sqlite, "is an SQLite database but not a graspsim result store (its tables: customers)"),
    (_damaged_store, "is a damaged SQLite database"),
    (_old_layout, "is a result store of another layout"),
])
def test_a_foreign_or_damaged_store_is_refused_and_left_untouched(make_file, why, tmp_path):
    out = tmp_path / "sweep"
    out.mkdir()
    db = out / STORE_NAME
    make_file(db)
    before = db.read_bytes()
    listing = sorted(p.name for p in out.iterdir())
    proc, lines = _cli([*MAP, "--out", str(out)], tmp_path)
    _one_line_exit_2(proc, lines)
    assert f"--out: got '{db}'" in lines[0] and why in lines[0]
    assert "left untouched: move or delete it, or choose another --out" in lines[0]
    assert db.read_bytes() == before  # never overwritten
    assert sorted(p.name for p in out.iterdir()) == listing  # and nothing written beside it


def test_our_own_store_still_resumes(tmp_path):
    """The check reads, never writes: a real store passes it and keeps its rows."""
    db = tmp_path / STORE_NAME
    with ResultStore(db, {"a": 1}) as s:
        s.add([{"key": "k", "controller": "pid", "input_noise": 0.0, "output_noise": 0.0, "seed": 0, "status": "ok"}])
    with ResultStore(db, {"a": 1}) as s:
        assert s.done_keys() == {"k"}
    db.write_bytes(b"")  # an empty file (a store killed as it was created) is a new store
    with ResultStore(db, {"a": 1}) as s:
        assert s.count() == 0
