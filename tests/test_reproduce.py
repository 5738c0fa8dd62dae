"""graspsim reproduce: the paper's numbers in one place, the table's arithmetic, the command end to end."""

from __future__ import annotations

import json
import math
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

from graspsim.experiments import reproduce

ROOT = Path(__file__).resolve().parents[1]


PAPER_CANDIDATES = tuple(d / "shared" / "paper" / "soft-tissue-grasping-paper.md" for d in (ROOT, *ROOT.parents))
"""shared/ in the checkout or beside it (or beside a folder holding it), as CI lays it."""


@pytest.fixture(scope="module")
def paper_text() -> str:
    """The paper's text, from the shared/ folder beside the checkout (as CI lays it). Outside CI a
    checkout without it skips; in CI (CI set) its absence fails, so the check never silently lapses."""
    for p in PAPER_CANDIDATES:
        if p.is_file():
            return p.read_text(encoding="utf-8")
    if os.environ.get("CI"):
        pytest.fail(f"the paper is not at any of {[str(p) for p in PAPER_CANDIDATES]}")
    pytest.skip("shared/paper is not beside this checkout")


NUM = r"(\d+\.\d+)\s*(?:×|\\times|\\cdot)\s*10\^\{(-?\d+)\}"
r"""A number as the paper writes it: 1.678×10^{-3} (prose and captions) or 2.1456 \cdot 10^{-6} (LaTeX)."""


def _num(m: re.Match, i: int = 1) -> float:
    return float(m.group(i)) * 10.0 ** int(m.group(i + 1))


def _paper_costs(text: str) -> dict[str, dict[str, float]]:
    """J per condition and controller as printed in Sec. V-A (prose) and Figs. 3-5 (captions)."""
    out: dict[str, dict[str, float]] = {}
    captions = {"input": r"Fig\. 3\.", "output": r"Fig\. 4\.", "both": r"Fig\. 5\."}
    for cond, head in captions.items():
        m = re.search(head + r"[^\n]*?Total costs are ([^\n]*)", text)
        assert m, cond
        out[cond] = {k.lower(): float(a) * 10.0 ** int(b)
                     for k, a, b in re.findall(r"(PID|FLDB|OLOPT|MPC)\s*=\s*" + NUM, m.group(1))}
    # Sec. V-A names each controller in prose, then "(total cost is X)".
    sec = text[text.index("A. No Noise"):text.index("B. With Added Input Noise")]
    phrases = {"open loop optimal": "olopt", "model predictive": "mpc", "feedback linearization": "fldb",
               "pid": "pid"}
    none: dict[str, float] = {}
    last = 0
    for m in re.finditer(r"total cost is " + NUM, sec):
        before = sec[last:m.start()].lower()
        named = max(phrases, key=lambda ph: before.rfind(ph))
        assert before.rfind(named) >= 0, before
        none[phrases[named]] = _num(m)
        last = m.end()
    out["none"] = none
    return out


def test_paper_costs_are_those_printed_in_the_paper(paper_text):
    """PAPER_COSTS against the numbers parsed from the paper's own text (Sec. V-A, Figs. 3-5)."""
    parsed = _paper_costs(paper_text)
    assert set(parsed) == set(reproduce.PAPER_COSTS)
    for cond, per in parsed.items():
        assert set(per) == set(reproduce.PAPER_CONTROLLERS), (cond, per)
        for name, j in per.items():
            # both are the paper's 4 significant digits: only the float round-off of x 10^k differs
            assert reproduce.PAPER_COSTS[cond][name] == pytest.approx(j, rel=1e-12), (cond, name)


def test_conditions_are_the_noise_levels_of_the_captions(paper_text):
    """Each caption states its level ("5% added input and output noise"); Sec. V-A has none."""
    levels = {}
    for fig, cond in (("3", "input"), ("4", "output"), ("5", "both")):
        m = re.search(rf"Fig\. {fig}\. Performance of candidate controllers with (\d+(?:\.\d+)?)% added "
                      r"(input and output|input|output) noise", paper_text)
        assert m, fig
        pct, kind = float(m.group(1)), m.group(2)
        levels[cond] = (pct if "input" in kind else 0.0, pct if "output" in kind else 0.0)
    assert "A. No Noise" in paper_text
    levels["none"] = (0.0, 0.0)
    assert reproduce.CONDITIONS == levels


def test_paper_rankings_agree_with_the_prose(paper_text):
    """The ranking the table compares against (from PAPER_COSTS) says what the prose of Sec. V says:
    V-A open loop best, PID worst; V-B FLDB best, open loop worst; V-C open loop best; V-D MPC best."""
    p = reproduce.PAPER_COSTS
    costs = {c: {n: [v, v] for n, v in p[c].items()} for c in p}
    s = reproduce.summarize(_rows(costs), list(reproduce.PAPER_CONTROLLERS))["measured"]
    rank = {c: s[c]["paper_ranking"] for c in s}
    assert "open loop optimal controller achieves the best performance" in paper_text
    assert "PID control is the worst" in paper_text
    assert rank["none"][0] == "olopt" and rank["none"][-1] == "pid"
    assert ("feedback linearization with deadbeat control is the best and the open loop optimal control is "
            "the worst") in paper_text
    assert rank["input"][0] == "fldb" and rank["input"][-1] == "olopt"
    assert "The open loop optimal control is the best, since it has no feedback" in paper_text
    assert rank["output"][0] == "olopt"
    assert "The MPC has the best overall performance" in paper_text
    assert rank["both"][0] == "mpc"


def test_paper_constants_obey_the_papers_relations(paper_text):
    """Sec. V's constants through the paper's own relations, not retyped: the liver values parsed
    from the text are the defaults; 50 N on the exponential law alpha (e^(beta x) - 1) holds the
    printed 73.24 mm; Eq. 25's rho is (73.24e-3 / 50)^2; the hold (Sec. II-B: 50 % of the peak
    force) is at ln(2) / beta = 46.21 mm."""
    from graspsim.params import CostWeights, TissueParams
    from graspsim.reference import Reference, ReferenceSpec

    m = re.search(r"m=(\d+(?:\.\d+)?)kg, d=(\d+(?:\.\d+)?)kg/s, \\alpha=(\d+(?:\.\d+)?)kg/s\^2\$ and "
                  r"\$\\beta=(\d+(?:\.\d+)?)\$", paper_text)
    assert m
    mass, damping, alpha, beta = map(float, m.groups())
    peak = float(re.search(r"maximum control input is (\d+(?:\.\d+)?)N", paper_text).group(1))
    x_max = float(re.search(r"maximum position and velocity are (\d+\.\d+)mm", paper_text).group(1)) * 1e-3
    rho = _num(re.search(r"\\rho = \\left\(.*?\\right\)\^2 = " + NUM, paper_text))
    t = TissueParams()
    assert (t.mass, t.damping, t.alpha, t.beta, t.peak_force) == (mass, damping, alpha, beta, peak)
    # 73.24 mm is printed to 0.005 mm; the force's slope there is alpha beta e^(beta x) = 1125 N/m,
    # so the printed position gives 50 N to within 1125 x 5e-6 = 5.6e-3 N
    assert alpha * math.expm1(beta * x_max) == pytest.approx(peak, abs=1125 * 5e-6)
    assert t.max_position == pytest.approx(x_max, abs=5e-6)
    # Eq. 25 as printed: (73.24e-3 / 50)^2 rounded to 5 digits, and the code's rho from the law
    assert (x_max / peak) ** 2 == pytest.approx(rho, abs=0.5e-10)
    assert CostWeights().rho(t) == pytest.approx(rho, rel=1e-4)
    ref = Reference(ReferenceSpec(), t)
    assert alpha * math.expm1(beta * ref.hold_position) == pytest.approx(peak / 2, rel=1e-12)
    assert ref.hold_position == pytest.approx(math.log(2.0) / beta, rel=1e-12)
    assert round(ref.hold_position * 1e3, 2) == 46.21


def test_paper_controller_settings_are_the_defaults(paper_text):
    """Sec. V's tuning, parsed from the text: PID gains, FLDB settling time, MPC horizons, t_f."""
    import inspect

    from graspsim.controllers.feedback.fldb import FLDBOptions
    from graspsim.controllers.feedback.pid import PIDGains
    from graspsim.controllers.mpc.nominal import MPC
    from graspsim.reference import ReferenceSpec

    m = re.search(r"K_p = (\d+)\$, \$K_i = (\d+)\$ and \$K_d = (\d+)\$", paper_text)
    assert m
    g = PIDGains()
    assert (g.kp, g.ki, g.kd) == tuple(map(float, m.groups()))
    m = re.search(r"settling time t_s for the feedback linearization controller with deadbeat control is set "
                  r"to (\d+(?:\.\d+)?) second; the prediction horizon t_p for the MPC and the applied control "
                  r"horizon t_a are both set to (\d+(?:\.\d+)?) second", paper_text)
    assert m
    assert FLDBOptions().settling_time == float(m.group(1))
    sig = inspect.signature(MPC.__init__).parameters
    assert sig["prediction_horizon"].default == float(m.group(2)) == sig["applied_horizon"].default
    m = re.search(r"t_0 = (\d+)s\$ and \$t_f = (\d+)s", paper_text)
    assert m and float(m.group(1)) == 0.0 and ReferenceSpec().t_final == float(m.group(2))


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
