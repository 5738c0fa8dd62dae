"""The SQLite result store: exact round trip, inf kept, resume by key, foreign configurations refused."""

from __future__ import annotations

import math
import os
import signal
import sqlite3
import subprocess
import sys
import time
from pathlib import Path

import pytest

from graspsim.errors import ConfigError
from graspsim.experiments.store import FIELD_NAMES, ResultStore, config_hash, run_key

ROOT = Path(__file__).resolve().parents[1]


def _record(key: str, j: float, status: str = "ok") -> dict:
    r = {n: None for n in FIELD_NAMES}
    r.update(key=key, controller="pid", input_noise=5.0, output_noise=0.0, seed=3, status=status, message="")
    for n in FIELD_NAMES:
        if n.startswith("J_"):
            r[n] = j
    return r


def test_round_trip_is_exact_and_keeps_inf(tmp_path):
    # Floats go through SQLite's 8-byte REAL: equality, not closeness. inf must stay inf, never NaN.
    cfg = {"a": 1}
    with ResultStore(tmp_path / "s.sqlite", cfg) as st:
        st.add([_record("k1", 0.1 + 0.2), _record("k2", math.inf, "diverged")])
    with ResultStore(tmp_path / "s.sqlite", cfg) as st:
        assert st.done_keys() == {"k1", "k2"}
        a, b = st.rows(["k1", "k2"])
    assert a["J_measured"] == 0.1 + 0.2 and a["seed"] == 3
    assert b["J_true"] == math.inf and b["status"] == "diverged"


def test_other_configuration_is_refused(tmp_path):
    ResultStore(tmp_path / "s.sqlite", {"scenario": {"seed": 0}, "backend": "ode"}).close()
    with pytest.raises(ConfigError) as exc:
        ResultStore(tmp_path / "s.sqlite", {"scenario": {"seed": 0}, "backend": "mujoco"})
    assert exc.value.field == "--out" and "backend" in str(exc.value)


def test_run_key_depends_on_every_part():
    base = dict(scenario={"noise": {"input_pct": 5.0}}, controller={"name": "pid", "options": {}},
                backend="ode", plant_options={}, version="v")
    k = run_key(**base)
    assert k == run_key(**dict(base))  # deterministic
    for part, other in [("scenario", {"noise": {"input_pct": 5.5}}), ("controller", {"name": "fldb", "options": {}}),
                        ("backend", "mujoco"), ("plant_options", {"x": 1}), ("version", "w")]:
        assert run_key(**{**base, part: other}) != k, part
    assert config_hash({"a": 1, "b": 2}) == config_hash({"b": 2, "a": 1})  # key order does not matter


def _cli(args, **kw):
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    return subprocess.Popen([sys.executable, "-m", "graspsim", *args], cwd=ROOT, env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, **kw)


# A short grasp (2 s, 0.1 ms period: 20,000 samples, ~10 ms a run) so the sweep has many small tasks.
SHORT = ["--hold-start", "0.5", "--hold-end", "1.0", "--ramp-down-end", "1.5", "--corner-width", "0.1",
         "--t-final", "2.0"]
MAP_ARGS = ["map", "--input-noise", "0:6:4", "--output-noise", "0:6:4", "--seeds", "8",
            "--controllers", "feedforward,fldb", "--workers", "1", "--seeds-per-task", "1", "--no-progress", *SHORT]


def test_sigkill_mid_sweep_then_resume_gives_the_uninterrupted_table(tmp_path):
    """Kill `graspsim map` with SIGKILL once some rows are committed; the same command finishes it.

    The resumed results.csv must equal, byte for byte, that of an uninterrupted run (the CSV holds
    no wall times), and the resumed run must have skipped the rows committed before the kill.
    """
    out = tmp_path / "killed"
    proc = _cli([*MAP_ARGS, "--out", str(out)], start_new_session=True)
    db = out / "store.sqlite"
    n_before = 0
    deadline = time.monotonic() + 60
    try:
        while time.monotonic() < deadline and proc.poll() is None:
            if db.exists():
                try:
                    with sqlite3.connect(db, timeout=1) as c:
                        n_before = c.execute("SELECT COUNT(*) FROM runs").fetchone()[0]
                except sqlite3.OperationalError:
                    n_before = 0
                if n_before >= 20:
                    os.killpg(proc.pid, signal.SIGKILL)
                    break
            time.sleep(0.01)
    finally:
        proc.wait(timeout=30)
    assert proc.returncode == -signal.SIGKILL, "the sweep finished before it could be killed"
    assert not (out / "results.csv").exists()
    total = 2 * 16 * 8
    assert 20 <= n_before < total

    resumed = _cli([*MAP_ARGS, "--out", str(out)])
    _, err = resumed.communicate(timeout=120)
    assert resumed.returncode == 0, err.decode()
    import json

    info = json.loads((out / "results.json").read_text())
    assert info["sweep"]["n_runs"] == total and info["sweep"]["resumed_from"] >= n_before

    fresh = tmp_path / "fresh"
    whole = _cli([*MAP_ARGS, "--out", str(fresh)])
    _, err = whole.communicate(timeout=120)
    assert whole.returncode == 0, err.decode()
    assert (out / "results.csv").read_bytes() == (fresh / "results.csv").read_bytes()

    # The same folder with another configuration: refused with exit 2 and a one-line message.
    other = _cli([*MAP_ARGS[:-len(SHORT)], *SHORT[:-1], "3.0", "--out", str(out)])
    _, err = other.communicate(timeout=60)
    assert other.returncode == 2
    assert "--out" in err.decode() and "another configuration" in err.decode()


def test_a_plans_keys_are_the_run_keys_of_each_runs_own_scenario():
    """The plan computes each (cell, seed)'s scenario dict once for all its controllers; every key
    must still be run_key of that run's own ``with_noise(...).as_dict()`` (with the task tag), and
    two controllers in one cell must differ by their key."""
    from graspsim.experiments.plan import SweepPlan, code_version
    from graspsim.experiments.specs import ControllerSpec
    from graspsim.presets import Scenario

    specs = (ControllerSpec("pid"), ControllerSpec.of("fldb", settling_time=0.05))
    plan = SweepPlan(controllers=specs, scenario=Scenario(), cells=((0.0, 5.0), (2.5, 0.0)), seeds=(0, 3),
                     tag=(("task", "t1"),))
    keys = set()
    for spec, cell, seed, key in plan.runs():
        scenario = {**Scenario().with_noise(cell[0], cell[1], seed).as_dict(), "task": {"task": "t1"}}
        assert key == run_key(scenario=scenario, controller=spec.identity(), backend="ode", plant_options={},
                              version=code_version())
        keys.add(key)
    assert len(keys) == 2 * 2 * 2
