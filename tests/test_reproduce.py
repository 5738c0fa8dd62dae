"""graspsim reproduce: the paper's numbers in one place, the table's arithmetic, the command end to end."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import pytest

from graspsim.experiments import reproduce

ROOT = Path(__file__).resolve().parents[1]


def test_paper_costs_are_those_of_sec_v():
    # Typed again from Sec. V-A..D and the captions of Figs. 3-5, independently of the module.
    paper = {
        "none": (6.931e-7, 7.333e-7, 9.145e-5, 5.850e-4),
        "input": (4.228e-3, 1.033e-3, 3.769e-4, 1.678e-3),
        "output": (2.686e-4, 6.165e-4, 1.050e-2, 2.910e-2),
        "both": (3.635e-3, 1.334e-3, 1.080e-2, 3.140e-2),
    }
    for cond, (olopt, mpc, fldb, pid) in paper.items():
        assert reproduce.PAPER_COSTS[cond] == {"olopt": olopt, "mpc": mpc, "fldb": fldb, "pid": pid}
    assert reproduce.CONDITIONS == {"none": (0, 0), "input": (5, 0), "output": (0, 5), "both": (5, 5)}


def _rows(costs):
    rows = []
    for cond, per in costs.items():
        i, o = reproduce.CONDITIONS[cond]
        for name, values in per.items():
            for s, j in enumerate(values):
                rows.append({"controller": name, "input_noise": i, "output_noise": o, "seed": s, "status": "ok",
                             "J_measured": j, "J_true": j})
    return rows


def test_table_ratios_and_rankings():
    p = reproduce.PAPER_COSTS
    costs = {c: {n: [2 * v, 2 * v] for n, v in p[c].items()} for c in p}  # everything twice the paper's
    costs["both"]["pid"] = [1e-9, 1e-9]  # PID best under both noises: ranking differs from the paper's
    s = reproduce.summarize(_rows(costs), ["pid", "fldb", "olopt", "mpc"])
    for conv in ("measured", "true"):
        assert s[conv]["none"]["controllers"]["olopt"]["ratio"] == pytest.approx(2.0, rel=1e-15)
        assert s[conv]["none"]["ranking"] == ["olopt", "mpc", "fldb", "pid"]
        assert s[conv]["none"]["ranking_matches"] is True
        assert s[conv]["both"]["ranking_matches"] is False and s[conv]["both"]["best_matches"] is False
        assert s[conv]["both"]["paper_ranking"] == ["mpc", "olopt", "fldb", "pid"]


def test_diverged_runs_show_in_the_table():
    costs = {c: {"pid": [1e-3, math.inf]} for c in reproduce.CONDITIONS}
    s = reproduce.summarize(_rows(costs), ["pid"])
    e = s["measured"]["input"]["controllers"]["pid"]
    assert e["mean"] == math.inf and e["n_diverged"] == 1
    text = reproduce.format_table(s, ["pid"], 2)
    assert "1/2 runs diverged" in text


SHORT = ["--hold-start", "0.5", "--hold-end", "1.0", "--ramp-down-end", "1.5", "--corner-width", "0.1",
         "--t-final", "2.0", "--sample-period", "1e-3"]


def test_reproduce_command_end_to_end(tmp_path):
    """A 2-s grasp at 1 ms, 2 seeds, a 2 x 2 map: every output file, both conventions, the recording."""
    names = ["pid", "fldb", "feedforward"]
    out, rrd = tmp_path / "rep", tmp_path / "rep.rrd"
    cmd = [sys.executable, "-m", "graspsim", "reproduce", "--controllers", ",".join(names), "--seeds", "2",
           "--map-seeds", "2", "--map-input-noise", "0,5", "--map-output-noise", "0,5", "--workers", "1",
           "--out", str(out), "--rerun", str(rrd), "--rerun-stride", "1", "--no-progress", *SHORT]
    res = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr
    assert "MEASURED" in res.stdout and "TRUE" in res.stdout and "ranking ours" in res.stdout
    for f in ("results.csv", "results.json", "map_results.csv", "table.txt", "fig2_tissue_reference.png",
              "fig3_input_noise.png", "fig4_output_noise.png", "fig5_input_output_noise.png",
              "fig6_map_measured.png", "store.sqlite"):
        assert (out / f).is_file(), f
    info = json.loads((out / "results.json").read_text())
    assert set(info["table"]) == {"measured", "true"} and info["seeds"] == [0, 1]
    assert info["versions"]["graspsim"] and info["conventions"]["sample_period"] == 1e-3
    lines = (out / "results.csv").read_text().splitlines()
    assert len(lines) == 1 + len(names) * 4 * 2
    from graspsim.viz import recording

    t, v = recording.read_series(rrd, f"/input/{names[0]}/position")
    assert t.shape == (2001,)
    # Run again: everything is in the store, nothing is re-run, the table is the same.
    res2 = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert res2.returncode == 0, res2.stderr
    assert json.loads((out / "results.json").read_text())["sweep"]["resumed_from"] == info["sweep"]["n_runs"]
    assert (out / "results.csv").read_text().splitlines() == lines


def test_mpc_study_command(tmp_path):
    """Two (t_p, t_a) pairs on a 2-s grasp at 1 ms: the table, solve times from MPC's info, the claims."""
    out = tmp_path / "mpc"
    cmd = [sys.executable, "-m", "graspsim", "mpc-study", "--prediction-horizons", "0.5", "--applied-horizons",
           "0.1,0.5", "--conditions", "none,input", "--seeds", "2", "--reference", "", "--workers", "1",
           "--out", str(out), "--no-progress", *SHORT]
    res = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr
    info = json.loads((out / "results.json").read_text())
    pts = info["measured"]["points"]
    assert {(p["condition"], p["applied_horizon"]) for p in pts} == {("none", 0.1), ("none", 0.5),
                                                                     ("input", 0.1), ("input", 0.5)}
    by = {(p["condition"], p["applied_horizon"]): p for p in pts}
    # 2 s / t_a re-plans per run, each timed by MPC itself
    assert by[("none", 0.1)]["solves_per_run"] == 20 and by[("none", 0.5)]["solves_per_run"] == 4
    assert all(p["solve_median_s"] > 0 for p in pts)
    assert (out / "mpc_study_measured.png").is_file()
    # Sec. V-E: a shorter applied horizon resists input noise. Re-planning every 0.1 s instead of
    # every 0.5 s corrects the drift 5x as often; measured mean J 1.2e-4 against 4.6e-4 (3.8x),
    # lower on each of the 2 seeds. A broken claim check (or MPC) fails here.
    claim = info["measured"]["claims"]["smaller_ta_resists_noise"]
    assert by[("input", 0.1)]["mean"] < by[("input", 0.5)]["mean"]
    assert claim["holds"] is True and claim["fraction"] == 1.0
    assert [c["means"] for c in claim["evidence"]] == [[by[("input", 0.1)]["mean"], by[("input", 0.5)]["mean"]]]
    # one t_p and no open-loop reference: the other claim cannot be judged, and says so
    assert info["measured"]["claims"]["larger_tp_approaches_open_loop"]["holds"] is None


def test_headline_ranking_is_the_papers_in_all_four_conditions(tmp_path):
    """The headline claim, reduced but real: ``graspsim reproduce`` at the paper preset (the full
    20 s at 0.1 ms, 200 000 steps per run, the paper's four controllers) with 3 seeds instead of 10
    and no map ranks the controllers as the paper does in every condition, under both cost
    conventions (~20 s on 2 loaded cores).

    The closest call is 5 % output noise, OLOPT < MPC: MPC re-plans from the noisy estimate and
    costs 0.04-0.14 % more on every one of seeds 0-9, so the ranking does not hang on the seeds.
    Every mean is also within 3x of the paper's single trial (measured 0.44-1.21 on the
    measured convention), so a ranking that matched by luck with broken costs would still fail.
    """
    out = tmp_path / "rep"
    res = subprocess.run([sys.executable, "-m", "graspsim", "reproduce", "--seeds", "3", "--map-seeds", "0",
                          "--workers", "1", "--out", str(out), "--no-progress"],
                         cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert res.returncode == 0, res.stderr
    info = json.loads((out / "results.json").read_text())
    assert info["seeds"] == [0, 1, 2]
    scenario = info["config"]["table"]["scenario"]
    assert scenario["conventions"]["sample_period"] == 1e-4 and scenario["reference_spec"]["t_final"] == 20.0
    assert [c["name"] for c in info["config"]["table"]["controllers"]] == list(reproduce.PAPER_CONTROLLERS)
    for conv in ("measured", "true"):
        table = info["table"][conv]
        assert {c: table[c]["ranking_matches"] for c in table} == {c: True for c in reproduce.CONDITIONS}, conv
        assert all(table[c]["controllers"][n]["n"] == 3 and table[c]["controllers"][n]["n_diverged"] == 0
                   for c in table for n in reproduce.PAPER_CONTROLLERS)
    ratios = {(c, n): e["ratio"] for c, b in info["table"]["measured"].items() for n, e in b["controllers"].items()}
    assert all(1 / 3 < r < 3 for r in ratios.values()), ratios


@pytest.mark.slow
def test_reproduce_defaults_rank_as_the_paper(tmp_path):
    """The main command on its defaults (~1 min on 2 cores): the ranking in every condition is the paper's."""
    out = tmp_path / "rep"
    res = subprocess.run([sys.executable, "-m", "graspsim", "reproduce", "--out", str(out), "--no-progress"],
                         cwd=ROOT, capture_output=True, text=True, timeout=900)
    assert res.returncode == 0, res.stderr
    table = json.loads((out / "results.json").read_text())["table"]["measured"]
    assert {c: table[c]["ranking_matches"] for c in table} == {c: True for c in reproduce.CONDITIONS}
