"""rerun recordings: read back with rerun's own chunk API, the logged series equal the trajectory."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("rerun")

from graspsim.controllers import make  # noqa: E402
from graspsim.presets import Conventions, Scenario  # noqa: E402
from graspsim.reference import ReferenceSpec  # noqa: E402
from graspsim.runner import run  # noqa: E402
from graspsim.viz import recording  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
SHORT = Scenario(
    reference_spec=ReferenceSpec(hold_start=0.5, hold_end=1.0, ramp_down_end=1.5, corner_width=0.1, t_final=2.0),
    conventions=Conventions(sample_period=1e-4),
)


def test_logged_series_equal_the_rollout(tmp_path):
    """Values are stored as float64: equality. Times are stored in integer ns: k dt to within 1 ns."""
    r = run(make("feedforward"), SHORT.with_noise(2.0, 3.0, 7))
    path = recording.save_rollouts(tmp_path / "r.rrd", {("both", "feedforward"): r})
    t, v = recording.read_series(path, "/both/feedforward/position")
    assert np.array_equal(v, r.x[:, 0])
    assert np.max(np.abs(t - r.t)) <= 1e-9
    _, u = recording.read_series(path, "/both/feedforward/applied_force")
    assert np.array_equal(u, r.u_applied)
    _, y = recording.read_series(path, "/both/feedforward/measurement")
    assert np.array_equal(y, r.y[:, 0]) and not np.array_equal(y, r.x[:-1, 0])  # noise is there
    paths = set(recording.entity_paths(path))
    for name in ("reference", "velocity", "commanded_force", "jaw", "tissue", "config"):
        assert f"/both/feedforward/{name}" in paths


def test_stride_decimates(tmp_path):
    r = run(make("feedforward"), SHORT)
    rec = recording.Recorder(tmp_path / "s.rrd")
    rec.log_rollout("none", "ff", r, stride=10)
    rec.close()
    t, v = recording.read_series(tmp_path / "s.rrd", "/none/ff/position")
    assert np.array_equal(v, r.x[::10, 0]) and t.shape == r.t[::10].shape


def test_run_and_view_commands(tmp_path):
    rrd = tmp_path / "run.rrd"
    cmd = [sys.executable, "-m", "graspsim", "run", "--controller", "feedforward", "--sample-period", "1e-3",
           "--rerun", str(rrd)]
    subprocess.run(cmd, cwd=ROOT, check=True, capture_output=True)
    t, v = recording.read_series(rrd, "/run/feedforward/position")
    assert t.shape == (20001,) and np.isfinite(v).all()
    out = subprocess.run([sys.executable, "-m", "graspsim", "view", str(rrd), "--print-command"], cwd=ROOT,
                         check=True, capture_output=True, text=True).stdout
    assert "rerun" in out and str(rrd) in out
    bad = subprocess.run([sys.executable, "-m", "graspsim", "view", str(tmp_path / "missing.rrd")], cwd=ROOT,
                         capture_output=True, text=True)
    assert bad.returncode == 2 and "missing.rrd" in bad.stderr


def test_rerun_is_imported_by_one_module_only():
    import re

    pat = re.compile(r"^\s*(import rerun|from rerun[ .])", re.M)
    hits = [p for d in ("graspsim", "controllers") for p in sorted((ROOT / d).rglob("*.py")) if pat.search(p.read_text())]
    assert [p.relative_to(ROOT).as_posix() for p in hits] == ["graspsim/viz/recording.py"]
