"""rerun recordings: read back with rerun's own chunk API, the logged series equal the trajectory,
the MPC plans and the EKF estimates are there at the times they were made, and the layout is in the file."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from graspsim.controllers import make
from graspsim.presets import Conventions, Scenario
from graspsim.reference import ReferenceSpec
from graspsim.runner import run
from graspsim.viz import recording  # imports rerun, a hard dependency: a broken install fails here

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


T_A = 0.25
"""MPC's applied horizon in the tests [s]: 8 plans over the 2-s grasp."""


@pytest.fixture(scope="module")
def mpc_rollout():
    """MPC (t_p = 0.5 s, t_a = 0.25 s, EKF) on the short grasp under 5 % input and output noise."""
    return run(make("mpc", prediction_horizon=0.5, applied_horizon=T_A), SHORT.with_noise(5.0, 5.0, 7))


@pytest.fixture(scope="module")
def mpc_recording(mpc_rollout, tmp_path_factory):
    path = tmp_path_factory.mktemp("rrd") / "mpc.rrd"
    ff = run(make("feedforward"), SHORT.with_noise(5.0, 5.0, 7))
    with recording.Recorder(path) as rec:
        rec.log_rollout("both", "mpc", mpc_rollout, stride=10)
        rec.log_rollout("both", "feedforward", ff, stride=10)
        rec.log_rollout("none", "feedforward", run(make("feedforward"), SHORT), stride=10)
    return path


def test_plans_appear_when_they_were_made(mpc_rollout, mpc_recording):
    """Plan i at t = i t_a (times in integer ns: to 1 ns); its points are the solver's mesh states.

    The strip's points are float32 in rerun: 1e-6 relative. Its first point is the plan's x0,
    the estimate at t_c, which the solver holds as an equality constraint (to 1e-9 m, IPOPT/fatrop
    constraint tolerance far below that).
    """
    solves = mpc_rollout.controller_info["solves"]
    plans = recording.read_strips(mpc_recording, "/both/mpc/plan/trajectory")
    assert len(plans) == len(solves) == 8
    t_plan = np.array([t for t, _ in plans])
    assert np.max(np.abs(t_plan - T_A * np.arange(8))) <= 1e-9
    states = mpc_rollout.trace["plan_state"]
    for i, (t_c, pts) in enumerate(plans):
        z = pts[:, 2] * recording.PLAN_POSITION_UNIT  # [m]
        assert np.allclose(z, states[i, :, 1], rtol=1e-6, atol=1e-9)
        tau = pts[:, 0] * recording.PLAN_TIME_UNIT  # time ahead of t_c [s]: 0 .. t_p on the 10 ms mesh
        assert np.allclose(tau, 0.01 * np.arange(51), atol=1e-6)
        assert abs(z[0] - solves[i]["x0"][0]) <= 1e-9 + 1e-6 * abs(z[0])
    # what then happened, drawn at the same moment: the true state on the same window
    actual = recording.read_strips(mpc_recording, "/both/mpc/plan/actual")
    assert [t for t, _ in actual] == [t for t, _ in plans]
    t_c, pts = actual[3]
    k = int(round(t_c / 1e-4))
    assert np.allclose(
        pts[:, 2] * recording.PLAN_POSITION_UNIT, mpc_rollout.x[k : k + 5001 : 100, 0], rtol=1e-6, atol=1e-9
    )
    # the applied part of each plan beside the position: starts at x0 at t_c
    t, v = recording.read_series(mpc_recording, "/both/mpc/plan/position")
    for i, s in enumerate(solves):
        at = np.flatnonzero(np.abs(t - s["t"]) <= 1e-9)
        assert v[at[-1]] == pytest.approx(s["x0"][0], abs=1e-12)  # float64: the solver's own x0


def test_estimates_at_the_sample_times(mpc_rollout, mpc_recording):
    """The estimate is logged at the sample times (every 10th: stride 10) and is the loop's own.

    At each re-plan sample it equals the x0 the plan started from (the loop's filter state;
    the same functions replayed in numba, against numpy in the controller: to 1e-12 m).
    Independent check of the band: with the filter's noise levels equal to the true ones the
    truth lies within +-2 sigma on about 95.4 % of the samples (a Gaussian's); errors are
    correlated over the 2-s run, hence the wide bounds 85-99.5 % (seed 7: 96 %).
    """
    n = mpc_rollout.u_cmd.shape[0]
    t, x1 = recording.read_series(mpc_recording, "/both/mpc/estimate/position")
    assert t.shape == (n // 10,) and np.max(np.abs(t - mpc_rollout.t[:n:10])) <= 1e-9
    _, x2 = recording.read_series(mpc_recording, "/both/mpc/estimate/velocity")
    for s in mpc_rollout.controller_info["solves"]:
        j = s["k"] // 10
        assert abs(x1[j] - s["x0"][0]) <= 1e-12 and abs(x2[j] - s["x0"][1]) <= 1e-10
    truth = mpc_rollout.x[:n:10]
    for name, est, col in (("position", x1, 0), ("velocity", x2, 1)):
        tl, lo = recording.read_series(mpc_recording, f"/both/mpc/estimate/{name}_low")
        _, hi = recording.read_series(mpc_recording, f"/both/mpc/estimate/{name}_high")
        assert np.array_equal(tl, t) and np.all(lo < est) and np.all(est < hi)
        assert np.allclose(hi - est, est - lo, rtol=1e-6)  # symmetric: x_hat +- 2 sigma
        inside = np.mean((lo <= truth[:, col]) & (truth[:, col] <= hi))
        assert 0.85 <= inside <= 0.995, (name, inside)
    # a controller without an estimator has none
    assert "/both/feedforward/estimate/position" not in set(recording.entity_paths(mpc_recording))


def test_the_blueprint_is_in_the_file(mpc_recording):
    views = recording.read_blueprint(mpc_recording)
    by_name = {v["name"]: v for v in views if v["contents"][0].startswith(("/both", "/none/feedforward/jaw"))}
    pos = by_name["mpc: position [m]"]
    assert pos["kind"] == "TimeSeries"
    assert set(pos["contents"]) == {f"/both/mpc/{n}" for n in ("position", "reference", "measurement", "plan/position")}
    force = by_name["feedforward: force [N]"]
    assert force["kind"] == "TimeSeries" and set(force["contents"]) == {
        f"/both/feedforward/{n}" for n in ("commanded_force", "applied_force", "reference_force")}
    est = by_name["mpc: estimate of x1 +-2 sigma [m]"]
    assert "/both/mpc/position" in est["contents"] and "/both/mpc/estimate/position_high" in est["contents"]
    plan = by_name["mpc: plan at the cursor (x: time ahead [10 ms], z: x1 [mm])"]
    assert plan["kind"] == "3D" and "/both/mpc/plan/trajectory" in plan["contents"]
    cost = by_name["both: cost J accumulated"]
    assert cost["kind"] == "TimeSeries" and set(cost["contents"]) == {
        "/both/mpc/cost/total", "/both/feedforward/cost/total"
    }
    jaw = by_name["none: jaw and tissue"]
    assert jaw["kind"] == "3D" and set(jaw["contents"]) == {"/none/feedforward/jaw", "/none/feedforward/tissue"}
    # one position and one force panel per run, one cost and one 3-D panel per condition
    assert sum(v["name"].endswith("position [m]") for v in views) == 3
    assert sum(v["name"].endswith("cost J accumulated") for v in views) == 2
    # every entity a panel names was logged
    logged = set(recording.entity_paths(mpc_recording))
    assert {c for v in views for c in v["contents"]} <= logged


def test_labels_rerun_would_escape(tmp_path):
    """A sweep label such as ``mpc_tp0.5_ta0.1`` or ``ff (t=1)``: the panels name the logged entities."""
    r = run(make("feedforward"), SHORT)
    path = recording.save_rollouts(tmp_path / "l.rrd", {("5% in", "ff (t=1)"): r, ("5% in", "mpc_tp0.5_ta0.1"): r},
                                   stride=100)
    logged = set(recording.entity_paths(path))
    named = {c for v in recording.read_blueprint(path) for c in v["contents"]}
    assert "/5__in/ff__t_1_/position" in named and "/5__in/mpc_tp0.5_ta0.1/position" in named
    assert named <= logged
    assert [(e.condition, e.controller) for e in recording.runs_in(path)] == [
        ("5__in", "ff__t_1_"), ("5__in", "mpc_tp0.5_ta0.1")]


@pytest.mark.parametrize("cost_state,cost_control", [("measured", "applied"), ("true", "commanded")])
def test_cost_accumulates_to_J(tmp_path, cost_state, cost_control):
    """The last value of cost/total is the run's J (Eq. 4), summed in another order: 1e-12 relative."""
    sc = Scenario(reference_spec=SHORT.reference_spec,
                  conventions=Conventions(sample_period=1e-4, cost_state=cost_state, cost_control=cost_control))
    r = run(make("pid"), sc.with_noise(3.0, 2.0, 1))
    path = recording.save_rollouts(tmp_path / "c.rrd", {("n", "pid"): r})
    t, j = recording.read_series(path, "/n/pid/cost/total")
    assert np.max(np.abs(t - r.t[::100])) <= 1e-9  # at 100 Hz, the last at t_f
    assert j[0] == 0.0 and np.all(np.diff(j) >= 0)
    assert j[-1] == pytest.approx(r.cost.total, rel=1e-12)
    other = "true" if cost_state == "measured" else "measured"
    assert abs(j[-1] - r.costs[other].total) > 1e-6 * r.cost.total  # the convention matters here
    for part in ("position", "velocity", "control"):
        _, jp = recording.read_series(path, f"/n/pid/cost/{part}")
        assert jp[-1] == pytest.approx(getattr(r.cost, part), rel=1e-12)


def test_plan_states_are_bounded(monkeypatch):
    """With room for 3 plans the MPC keeps evenly spaced ones (halving), each the solver's own."""
    from graspsim.controllers.mpc import nominal as mpc_module

    c = make("mpc", prediction_horizon=0.5, applied_horizon=T_A)
    monkeypatch.setattr(mpc_module, "PLAN_STATE_VALUES", 3 * 3 * (c.n_intervals + 1))
    r = run(c, SHORT)
    tr = r.trace
    assert list(tr["plan_index"]) == [0, 4]  # 0..3 kept, halved to 0, 2; 4 added, halved to 0, 4
    assert tr["plan_state"].shape == (2, c.n_intervals + 1, 3)
    for q, i in enumerate(tr["plan_index"]):
        assert tr["plan_state"][q, 0, 0] == tr["plan_time"][i]
        assert tr["plan_state"][q, 0, 1] == pytest.approx(c.solves[i]["x0"][0], abs=1e-9)
    # the planned forces are kept for the same solves (bounded with them), each its solve's own
    assert c.plan_index == [0, 4] and len(c.plans) == 2 and len(c.solves) == 8
    assert c.plan(4) is c.plans[1] and c.plan(0) is c.plans[0] and c.plan(2) is None and c.plan(8) is None
    assert c.solves[4]["objective"] == pytest.approx(c.resolve(4).objective, rel=1e-6)
    assert np.max(np.abs(c.plan(4) - c.resolve(4).u)) <= 1e-6 * np.max(np.abs(c.plan(4)))


def test_max_plans_thins_the_drawing(mpc_rollout, tmp_path):
    rec = recording.Recorder(tmp_path / "p.rrd")
    rec.log_rollout("both", "mpc", mpc_rollout, stride=100, max_plans=3)
    rec.close()
    plans = recording.read_strips(tmp_path / "p.rrd", "/both/mpc/plan/trajectory")
    assert np.allclose([t for t, _ in plans], [0.0, 3 * T_A, 6 * T_A], atol=1e-9)


def test_view_dry_run(mpc_recording, tmp_path):
    """``view --dry-run`` prints the recording's own layout; a file without one gets it built."""
    out = subprocess.run([sys.executable, "-m", "graspsim", "view", str(mpc_recording), "--dry-run"], cwd=ROOT,
                         check=True, capture_output=True, text=True).stdout
    assert "3 run(s); blueprint: the recording's own" in out
    assert "mpc: plan at the cursor" in out and "/both/mpc/estimate/position_low" in out
    assert out.strip().splitlines()[-1] == "viewer: " + " ".join(recording.viewer_command(mpc_recording))
    import rerun as rr  # a bare recording, as an older graspsim wrote: no blueprint

    bare = tmp_path / "bare.rrd"
    stream = rr.RecordingStream("graspsim")
    stream.save(str(bare))
    stream.send_columns("/run/pid/position", indexes=[rr.TimeColumn("time", duration=[0.0, 0.1])],
                        columns=rr.Scalars.columns(scalars=[0.0, 1e-3]))
    with stream:
        pass
    stream.disconnect()
    out = subprocess.run([sys.executable, "-m", "graspsim", "view", str(bare), "--dry-run"], cwd=ROOT,
                         check=True, capture_output=True, text=True).stdout
    assert "1 run(s); blueprint: built from its entities" in out and "pid: force [N]" in out
    assert out.strip().endswith(".rbl")
    rbl = recording.save_blueprint(tmp_path / "b.rbl", recording.runs_in(bare))
    from rerun.chunk import RrdReader

    assert len(RrdReader(str(rbl)).blueprints()) == 1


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
    hits = [
        p for d in ("graspsim", "controllers") for p in sorted((ROOT / d).rglob("*.py")) if pat.search(p.read_text())
    ]
    assert [p.relative_to(ROOT).as_posix() for p in hits] == ["graspsim/viz/recording.py"]
