"""Truth and belief kept apart, and the robustness map ``graspsim mismatch``."""

from __future__ import annotations

import json
import math
from dataclasses import replace

import numpy as np
import pytest
from scipy.optimize import brentq

from graspsim.controllers import make
from graspsim.controllers.estimation.state_ekf import ekf_params
from graspsim.controllers.feedback.fldb import deadbeat_coefficients
from graspsim.errors import ConfigError
from graspsim.experiments import grammar, mismatch
from graspsim.params import CostWeights, TissueParams
from graspsim.presets import Conventions, Scenario
from graspsim.tissues.exponential import steady_input

LIVER = TissueParams()
BELIEF = TissueParams(mass=2.5, damping=0.8, alpha=40.0, beta=12.0)



def _png_size(path) -> tuple[int, int]:
    """(width, height) of a PNG from its IHDR header, after checking the PNG signature."""
    raw = path.read_bytes()
    assert raw[:8] == b"\x89PNG\r\n\x1a\n" and raw[12:16] == b"IHDR", f"{path.name} is not a PNG"
    return int.from_bytes(raw[16:20], "big"), int.from_bytes(raw[20:24], "big")

def _same_task_truths():
    """Two truths that set the same task (hold position, peak force) but differ in every parameter.

    The hold is at half the peak force: ln(1 + P / (2 alpha)) / beta. Truth 2 doubles alpha and
    picks beta to keep that position; rho is given explicitly so Eq. 25 does not differ either.
    """
    t1 = LIVER
    x_h = math.log1p(0.5 * t1.peak_force / t1.alpha) / t1.beta
    t2 = TissueParams(mass=3.0, damping=1.0, alpha=50.0, beta=math.log1p(0.5 * 50.0 / 50.0) / x_h)
    return t1, t2


def _scenario(truth, model, **kw):
    rho = (LIVER.max_position / LIVER.peak_force) ** 2
    return Scenario(tissue=truth, model=model, weights=CostWeights(control=rho),
                    conventions=Conventions(sample_period=1e-3), **kw)


# ------------------------------------------------------------------ the scenario's rule
def test_belief_defaults_to_truth_and_takes_the_actuators_peak_force():
    s = Scenario()
    assert s.belief == s.tissue and not s.mismatched
    m = Scenario(tissue=LIVER, model=replace(BELIEF, peak_force=80.0))
    assert m.belief.peak_force == LIVER.peak_force  # the limit is the task's
    assert m.belief.alpha == BELIEF.alpha and m.mismatched
    assert m.actuator_limit == LIVER.peak_force
    # the task's rho is Eq. 25 on the truth, not on the model
    assert Scenario(tissue=LIVER, model=BELIEF).task_weights.control == pytest.approx(2.1456e-6, rel=1e-4)
    # x_r is the truth's, u_r of the belief reference the model's (Eq. 5 at the true x_r)
    ref, bref = m.reference, m.belief_reference
    t = np.linspace(0, 20, 401)
    np.testing.assert_array_equal(ref.position(t), bref.position(t))
    np.testing.assert_allclose(bref.steady_input(t), steady_input(ref.position(t), BELIEF.alpha, BELIEF.beta))
    assert ref.steady_input(np.array([5.0]))[0] == pytest.approx(0.5 * LIVER.peak_force, rel=1e-12)


def test_truth_and_belief_in_the_record_and_the_store_key():
    from graspsim.experiments.sweep import ControllerSpec, SweepPlan

    a, b = Scenario(), Scenario(model=BELIEF)
    assert a.as_dict()["model"] == a.as_dict()["tissue"]
    assert b.as_dict()["model"]["alpha"] == BELIEF.alpha and b.as_dict()["tissue"]["alpha"] == LIVER.alpha
    spec = (ControllerSpec.of("pid"),)
    pa = SweepPlan(spec, a, ((0.0, 0.0),), (0,))
    pb = SweepPlan(spec, b, ((0.0, 0.0),), (0,))
    assert pa.keys() != pb.keys()  # only the belief differs: never the same stored run
    assert pb.config()["scenario"]["model"]["alpha"] == BELIEF.alpha


# ------------------------------------------------------------------ no controller reads the truth
def _fingerprint(name: str, scenario: Scenario, **options) -> dict[str, np.ndarray]:
    """What a controller computed from ``scenario`` at reset (and, for MPC, its first plan)."""
    c = make(name, **options)
    c.reset(scenario)
    out = {}
    for attr in ("_params", "_table", "_state"):
        if hasattr(c, attr):
            out[attr] = np.array(getattr(c, attr), dtype=float)
    if name.startswith("mpc"):  # the cold first solve and warm re-plans over 0.25 s
        dt = scenario.conventions.sample_period
        for k in range(int(round(0.25 / dt))):
            c.act(k, k * dt, np.zeros(2))
        assert len(c.plans) >= 3
        out["plans"] = np.array(c.plans)
    return out


MODEL_BASED = [
    ("fldb", {}),
    ("fldb-adaptive", {}),
    ("fldb-adaptive", {"estimator": "rls"}),
    ("feedforward", {}),
    ("pid", {}),
    ("olopt", {"control_interval": 0.1, "tol": 1e-8}),
    ("mpc", {"control_interval": 0.01, "prediction_horizon": 0.2, "applied_horizon": 0.1}),
    ("mpc_rti", {"control_interval": 0.01, "prediction_horizon": 0.2, "applied_horizon": 0.05}),
]


@pytest.mark.parametrize("name,options", MODEL_BASED, ids=[n for n, _ in MODEL_BASED])
def test_no_controller_reads_the_truth(name, options):
    """Two truths with the same task and the same belief must give the same law or plan.

    Tolerance: the truths' hold positions agree to one ulp (beta of truth 2 is computed from it),
    so the tables may differ by ~1e-16 relative; a controller that reads the truth's m, d, alpha
    or beta differs by O(1) (checked below: the truth given as the belief changes the law).
    """
    t1, t2 = _same_task_truths()
    s1, s2 = _scenario(t1, BELIEF), _scenario(t2, BELIEF)
    np.testing.assert_allclose(s1.reference_samples().x_ref, s2.reference_samples().x_ref, rtol=1e-13, atol=1e-16)
    f1, f2 = _fingerprint(name, s1, **options), _fingerprint(name, s2, **options)
    assert f1.keys() == f2.keys()
    for k in f1:
        # IPOPT stops at its tolerance: plans of an identical NLP are identical, of a 1-ulp
        # different reference within the solver's tolerance
        tol = 1e-6 if name in ("olopt", "mpc", "mpc_rti") else 1e-12
        np.testing.assert_allclose(f1[k], f2[k], rtol=tol, atol=tol * 1e-3, err_msg=f"{name}.{k}")
    if name != "pid":  # the same check can fail: believing the truth changes the law
        f_truth = _fingerprint(name, _scenario(t1, None), **options)
        assert any(not np.allclose(f1[k], f_truth[k], rtol=1e-6) for k in f1), name


def test_ekf_models_the_belief():
    t1, t2 = _same_task_truths()
    p1, p2 = ekf_params(_scenario(t1, BELIEF)), ekf_params(_scenario(t2, BELIEF))
    np.testing.assert_array_equal(p1, p2)
    np.testing.assert_array_equal(p1[:4], [BELIEF.mass, BELIEF.damping, BELIEF.alpha, BELIEF.beta])


# ------------------------------------------------------------------ FLDB with a wrong model
def _fldb_steady_error(truth: TissueParams, model: TissueParams, settling_time: float = 0.1) -> float:
    """Steady-state error x - r at the hold predicted from Eq. 8-11 under a wrong alpha/beta.

    The plant m x'' + d x' + F_t(x) = u with FLDB's u = m v + d x2 + F_m(x) (the model's mass and
    damping taken equal to the plant's) gives x'' = a1 x + a2 x' + a3 r - (F_t(x) - F_m(x)) / m.
    At rest at the hold (x' = x'' = 0, a3 = -a1): a1 (x - r) = dF(x) / m, with
    dF = alpha_t (e^{beta_t x} - 1) - alpha_m (e^{beta_m x} - 1). Solved exactly (brentq);
    T(s) of Eq. 10 has DC gain 1 and predicts no error at all.
    """
    a1, _, a3 = deadbeat_coefficients(settling_time)
    assert a3 == -a1
    r = math.log1p(0.5 * truth.peak_force / truth.alpha) / truth.beta  # the task's hold (truth)

    def g(x):
        dF = steady_input(x, truth.alpha, truth.beta) - steady_input(x, model.alpha, model.beta)
        return a1 * x + a3 * r - dF / truth.mass

    return brentq(g, r - 0.5 * r, r + 0.5 * r, xtol=1e-15) - r


@pytest.mark.parametrize("scale", [(2.0, 1.0), (1.0, 0.5), (0.5, 2.0)])
def test_fldb_with_a_wrong_model_leaves_the_predicted_steady_error(scale):
    """The hold error of the simulated loop equals the prediction, and is far from T(s)'s zero.

    Tolerance 1e-9 m: at rest the held force equals the continuous law and RK4 keeps an
    equilibrium to round-off, and the transient (poles at -43.9 1/s) has decayed for 8 s.
    """
    from graspsim.runner import run

    truth = replace(LIVER, alpha=LIVER.alpha * scale[0], beta=LIVER.beta * scale[1])
    s = Scenario(tissue=truth, model=LIVER)
    r = run(make("fldb"), s)
    k = int(round(8.9 / s.conventions.sample_period))
    err = r.x[k, 0] - r.x_ref[k, 0]
    pred = _fldb_steady_error(truth, LIVER)
    assert abs(pred) > 1e-4  # a real departure from T(s) (0.1 mm or more)
    assert err == pytest.approx(pred, abs=1e-9)
    # the linearised loop: e ~ dF(r) / (m a1 - dF'(r)), correct to first order in the error
    a1 = deadbeat_coefficients(0.1)[0]
    x_h = r.x_ref[k, 0]
    dF = steady_input(x_h, truth.alpha, truth.beta) - steady_input(x_h, LIVER.alpha, LIVER.beta)
    dK = truth.alpha * truth.beta * math.exp(truth.beta * x_h) - LIVER.alpha * LIVER.beta * math.exp(LIVER.beta * x_h)
    lin = dF / (truth.mass * a1 - dK)
    assert lin == pytest.approx(pred, rel=0.1)


def test_fldb_with_the_right_model_holds_exactly():
    """Control for the test above: with the belief equal to the truth the hold error is round-off."""
    from graspsim.runner import run

    s = Scenario(model=LIVER)
    r = run(make("fldb"), s)
    k = int(round(8.9 / s.conventions.sample_period))
    assert abs(r.x[k, 0] - r.x_ref[k, 0]) < 1e-9


# ------------------------------------------------------------------ the map
def test_parse_scales():
    assert grammar.parse_scales("0.33:3:9", "--alpha-scale")[0] == pytest.approx(0.33)
    v = grammar.parse_scales("0.33:3:9", "--alpha-scale")
    assert v[-1] == pytest.approx(3.0) and len(v) == 9
    assert np.allclose(np.diff(np.log(v)), math.log(3 / 0.33) / 8)  # log-spaced
    assert grammar.parse_scales("0.5,2", "x") == (0.5, 2.0)
    for bad in ("0:3:9", "-1:3:3", "3:1:4", "1:2:0", "1:2", "a", "nan", "1:inf:3", "0", "1,1"):
        with pytest.raises(ConfigError):
            grammar.parse_scales(bad, "--alpha-scale")


def test_cell_truth_scales_the_model():
    s = Scenario(tissue=replace(LIVER, mass=3.0), model=LIVER)
    c = mismatch.cell_scenario(s, 2.0, 0.5)
    assert (c.tissue.alpha, c.tissue.beta, c.tissue.mass) == (50.0, 7.5, 3.0)
    assert c.belief == LIVER


@pytest.mark.parametrize("argv", [
    ["--alpha-scale", "0:3:9"],
    ["--beta-scale", "3:1:4"],
    ["--model-alpha", "-1"],
    ["--model-beta", "0"],
    ["--model-tissue", "qlv", "--model-param", "tau=0,5"],
    ["--model-tissue", "nonsense"],
    ["--controllers", "pid,nope"],
])
def test_mismatch_bad_input_exits_2_writing_nothing(tmp_path, capsys, argv):
    from graspsim.cli import main

    out = tmp_path / "m"
    assert main(["mismatch", "--out", str(out), "--no-progress", *argv]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("graspsim: error:")
    assert not out.exists()


def test_model_options_from_flags_and_toml(tmp_path):
    from graspsim.cli import build_parser
    from graspsim.commands.common import scenario_from_args

    p = build_parser()
    s = scenario_from_args(p.parse_args(["run", "--model-alpha", "50", "--beta", "20"]))
    assert s.tissue.beta == 20.0 and s.belief.beta == 20.0 and s.belief.alpha == 50.0 and s.tissue.alpha == 25.0
    assert scenario_from_args(p.parse_args(["run"])).model is None
    cfg = tmp_path / "c.toml"
    cfg.write_text('[tissue]\nalpha = 30.0\n[model.tissue]\nname = "exponential"\nbeta = 10.0\n')
    s = scenario_from_args(p.parse_args(["run", "--config", str(cfg), "--model-mass", "4"]))
    assert (s.tissue.alpha, s.belief.alpha, s.belief.beta, s.belief.mass, s.tissue.beta) == (
        30.0, 30.0, 10.0, 4.0, 15.0
    )
    for text in ('[model.tissue]\npeak_force = 3.0\n', '[model.tissue]\nname = "nonsense"\n', '[model]\nalpha = 3.0\n',
                 '[model.tissue]\nalpha = -3.0\n'):
        cfg.write_text(text)
        with pytest.raises(ConfigError):
            scenario_from_args(p.parse_args(["run", "--config", str(cfg)]))


def test_tiny_mismatch_map_writes_and_resumes(tmp_path, capsys):
    """2 x 2 cells x 2 seeds of PID and FLDB at 1 ms: outputs, statistics, per-cell truth, resume."""
    import csv

    from graspsim.cli import main
    from graspsim.runner import run

    out = tmp_path / "mm"
    argv = ["mismatch", "--alpha-scale", "0.5:2:2", "--beta-scale", "0.8,1.25", "--seeds", "2",
            "--controllers", "pid,fldb", "--sample-period", "1e-3", "--workers", "1", "--no-progress",
            "--out", str(out)]
    assert main(argv) == 0
    for f in ("results.csv", "results.json", "mismatch_map_measured.png", "mismatch_map_true.png", "store.sqlite"):
        assert (out / f).is_file(), f
    for f in ("mismatch_map_measured.png", "mismatch_map_true.png"):
        # a winner panel and one J panel per controller, each 4.2 x 4 in at 110 dpi
        assert _png_size(out / f) == (round(4.2 * 3 * 110), round(4 * 110)), f
    res = json.loads((out / "results.json").read_text())
    assert res["sweep"]["n_runs"] == 16 and res["sweep"]["resumed_from"] == 0
    cells = res["cells_measured"]
    assert [(c["alpha_scale"], c["beta_scale"]) for c in cells] == [(0.5, 0.8), (0.5, 1.25), (2.0, 0.8), (2.0, 1.25)]
    assert all(c["n_seeds"] == 2 and set(c["win_probability"]) == {"pid", "fldb"} for c in cells)
    assert all(abs(sum(c["win_probability"].values()) - 1.0) < 1e-12 for c in cells)
    assert not any(c["significant"] for c in cells)  # 2 seeds: p >= 0.5 (stats.py)
    assert res["config"]["cells"][2]["scenario"]["tissue"]["alpha"] == 50.0
    assert res["config"]["cells"][2]["scenario"]["model"]["alpha"] == 25.0
    rows = list(csv.DictReader((out / "results.csv").open()))
    assert len(rows) == 16 and len({r["key"] for r in rows}) == 16
    # a row is the run of its cell's truth under the liver model, redone here directly
    row = next(
        r for r in rows
        if (r["alpha_scale"], r["beta_scale"], r["controller"], r["seed"]) == ("2.0", "0.8", "fldb", "1")
    )
    s = Scenario(tissue=replace(LIVER, alpha=50.0, beta=12.0), model=LIVER,
                 conventions=Conventions(sample_period=1e-3)).with_noise(5.0, 5.0, 1)
    assert float(row["J_measured"]) == run(make("fldb"), s).costs["measured"].total
    # the same command again resumes: nothing is run twice
    assert main(argv) == 0
    res2 = json.loads((out / "results.json").read_text())
    assert res2["sweep"]["resumed_from"] == 16
    assert res2["cells_measured"] == cells


# ------------------------------------------------------------------ the QLV form (--tissue qlv)
def _qlv_scenario(**kw):
    from graspsim import tissues

    return Scenario(plant_tissue=tissues.make("qlv"), conventions=Conventions(sample_period=1e-3), **kw)


def test_parse_fractions():
    v = grammar.parse_fractions("0:0.8:5", "--relaxation")
    assert v == (0.0, 0.2, 0.4, 0.6, 0.8)  # linear, inclusive, 0 allowed
    assert grammar.parse_fractions("0.5", "x") == (0.5,)
    for bad in ("0:1:3", "-0.1:0.5:3", "0.5:0.2:3", "1", "0:0.5", "x", "nan", "0.2,0.2", "0:0.5:0"):
        with pytest.raises(ConfigError):
            grammar.parse_fractions(bad, "--relaxation")


def test_qlv_cell_scales_every_tau_and_keeps_the_proportions():
    s = _qlv_scenario()
    c = mismatch.qlv_cell_scenario(s, 10.0, 0.8)
    rec = c.plant_tissue
    assert rec.tau == (5.0, 50.0)  # the defaults (0.5 s, 5 s) times 10
    assert rec.g == pytest.approx((0.48, 0.32), rel=1e-15)  # 0.3 : 0.2 kept, summing to 0.8
    assert rec.g_inf == pytest.approx(0.2, rel=1e-14)
    assert (rec.alpha, rec.beta) == (s.tissue.alpha, s.tissue.beta) and c.belief == s.tissue
    assert c.for_controllers().plant_tissue is None  # the controllers get the exponential belief only
    with pytest.raises(ConfigError):
        mismatch.qlv_base(Scenario())  # the exponential plant has no relaxation to scale


def test_zero_relaxation_is_the_exponential_plant():
    """R = 0 leaves g_inf = 1: F = F_e exactly, so J equals the exponential plant's (same seed, same
    controller) to round-off. The 4-state RK4 does the 2-state one's arithmetic plus zero terms, so
    the tolerance is 1e-12 relative (it is met exactly on this machine)."""
    from graspsim.runner import run

    q = mismatch.qlv_cell_scenario(_qlv_scenario(), 3.0, 0.0).with_noise(5.0, 5.0, 3)
    e = mismatch.cell_scenario(Scenario(conventions=Conventions(sample_period=1e-3)), 1.0, 1.0).with_noise(5.0, 5.0, 3)
    for name in ("pid", "fldb"):
        jq, je = run(make(name), q).costs, run(make(name), e).costs
        for conv in ("measured", "true"):
            assert jq[conv].total == pytest.approx(je[conv].total, rel=1e-12, abs=0.0)
    # and relaxation makes a difference the test can see
    r = mismatch.qlv_cell_scenario(_qlv_scenario(), 1.0, 0.5).with_noise(5.0, 5.0, 3)
    assert run(make("fldb"), r).costs["true"].total > 1.01 * run(make("fldb"), e).costs["true"].total


@pytest.mark.parametrize("argv", [
    ["--tissue", "qlv", "--relaxation", "0:1:3"],
    ["--tissue", "qlv", "--relaxation", "-0.1"],
    ["--tissue", "qlv", "--tau-scale", "0:10:3"],
    ["--tissue", "qlv", "--tau-scale", "-1"],
    ["--tissue", "qlv", "--alpha-scale", "0.5:2:3"],
    ["--tissue", "qlv", "--tissue-param", "g=0,0"],
    ["--tau-scale", "0.1:10:3"],
    ["--relaxation", "0.5"],
    ["--tissue", "kelvin-voigt"],
])
def test_qlv_mismatch_bad_axes_exit_2_writing_nothing(tmp_path, capsys, argv):
    from graspsim.cli import main

    out = tmp_path / "m"
    assert main(["mismatch", "--out", str(out), "--no-progress", *argv]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("graspsim: error:")
    assert not out.exists()


def test_tiny_qlv_mismatch_map(tmp_path, capsys):
    """2 x 2 cells (tau scale, relaxation) x 2 seeds of PID and FLDB at 1 ms: outputs, axes, per-cell
    truth; the R = 0 cells reproduce the exponential plant's J, and a row is its cell's run redone."""
    import csv

    from graspsim.cli import main
    from graspsim.runner import run

    out = tmp_path / "mq"
    argv = ["mismatch", "--tissue", "qlv", "--tau-scale", "0.5,2", "--relaxation", "0,0.6", "--seeds", "2",
            "--controllers", "pid,fldb", "--sample-period", "1e-3", "--workers", "1", "--no-progress",
            "--out", str(out)]
    assert main(argv) == 0
    for f in ("results.csv", "results.json", "mismatch_map_measured.png", "mismatch_map_true.png"):
        assert (out / f).is_file(), f
    res = json.loads((out / "results.json").read_text())
    assert res["form"] == "qlv" and res["scales"] == {"tau_scale": [0.5, 2.0], "relaxation": [0.0, 0.6]}
    cells = res["cells_measured"]
    assert [(c["tau_scale"], c["relaxation"]) for c in cells] == [(0.5, 0.0), (0.5, 0.6), (2.0, 0.0), (2.0, 0.6)]
    assert res["robustness_measured"]["known_model_cell"] == [0.5, 0.0]
    pt = res["config"]["cells"][3]["scenario"]["plant_tissue"]
    assert pt["model"] == "qlv" and pt["tau"] == [1.0, 10.0] and sum(pt["g"]) == pytest.approx(0.6)
    assert res["config"]["cells"][3]["scenario"]["model"]["alpha"] == 25.0
    rows = list(csv.DictReader((out / "results.csv").open()))
    assert len(rows) == 16 and {"tau_scale", "relaxation"} <= set(rows[0])
    by = {(r["tau_scale"], r["relaxation"], r["controller"], r["seed"]): float(r["J_measured"]) for r in rows}
    for c, s in (("pid", "0"), ("fldb", "1")):  # no relaxation: tau does not matter, and it is the exponential
        assert by[("0.5", "0.0", c, s)] == by[("2.0", "0.0", c, s)]
        e = Scenario(conventions=Conventions(sample_period=1e-3)).with_noise(5.0, 5.0, int(s))
        assert by[("0.5", "0.0", c, s)] == pytest.approx(run(make(c), e).costs["measured"].total, rel=1e-12)
    q = mismatch.qlv_cell_scenario(_qlv_scenario(), 2.0, 0.6).with_noise(5.0, 5.0, 1)
    assert by[("2.0", "0.6", "fldb", "1")] == run(make("fldb"), q).costs["measured"].total
    assert main(argv) == 0  # resumes
    assert json.loads((out / "results.json").read_text())["sweep"]["resumed_from"] == 16


# ------------------------------------------------------------------ known-model baselines (@model=truth)
def test_known_model_spec_runs_on_the_truth_and_keys_apart():
    """``fldb@model=truth`` is FLDB with the plant's tissue as its model: at a mismatched cell it holds
    the reference to round-off (the test above's control, 1e-9 m), where the belief's FLDB leaves
    the predicted error; its label and store key differ from the belief's run."""
    from graspsim.experiments.sweep import ControllerSpec, parse_spec, run_one
    from graspsim.runner import run

    known = parse_spec("fldb@model=truth")
    assert known.label == "fldb@model=truth" and known.knows_truth
    assert parse_spec("fldb").identity() == {"name": "fldb", "options": {}}  # old keys unchanged
    assert known.identity() != parse_spec("fldb").identity()
    truth = replace(LIVER, alpha=50.0, beta=12.0)
    s = Scenario(tissue=truth, model=LIVER)
    ks = known.scenario_for(s)
    assert ks.belief == truth and not ks.mismatched
    r = run(known.make(), ks)
    k = int(round(8.9 / s.conventions.sample_period))
    assert abs(r.x[k, 0] - r.x_ref[k, 0]) < 1e-9
    # the sweep's record of it is that run's J (noise-free: no seed enters)
    assert run_one(known, s, "ode", {}, key="")["J_measured"] == r.costs["measured"].total
    # the belief's FLDB pays for its steady hold error (about 1.9x here)
    assert run_one(ControllerSpec("fldb"), s, "ode", {}, key="")["J_measured"] > r.costs["measured"].total


def test_known_model_of_a_qlv_truth_is_the_qlv_law():
    from graspsim import tissues

    s = Scenario(plant_tissue=tissues.make("qlv"), model=LIVER)
    assert s.belief_record.model == "exponential"
    assert s.with_known_model().belief_record == s.plant_record


@pytest.mark.parametrize("text", ["fldb@model=oracle", "fldb@model="])
def test_known_model_bad_value_is_named(text):
    from graspsim.experiments.sweep import parse_spec

    with pytest.raises(ConfigError) as e:
        parse_spec(text)
    assert "model=" in str(e.value) and "model=truth" in str(e.value)


# ------------------------------------------------------------------ learners against the known model
def test_learning_goal_counts_by_hand():
    """Three cells, J by hand: the ratio to F@model=truth, within 10 %, and beating the nominal F
    only where F loses more than 10 % (or diverged)."""
    inf = math.inf
    cells = [
        {"alpha_scale": 1.0, "beta_scale": 1.0, "mean": {"mpc": 1.05, "mpc@model=truth": 1.0, "mpc-adaptive": 1.08}},
        {"alpha_scale": 2.0, "beta_scale": 1.0, "mean": {"mpc": 3.0, "mpc@model=truth": 1.0, "mpc-adaptive": 1.5}},
        {"alpha_scale": 0.5, "beta_scale": 1.0, "mean": {"mpc": inf, "mpc@model=truth": 2.0, "mpc-adaptive": 2.1}},
    ]
    names = ["mpc", "mpc@model=truth", "mpc-adaptive", "pid"]
    for c in cells:
        c["mean"]["pid"] = 1.0
    g = mismatch.learning_goal(cells, names)
    assert list(g) == ["mpc-adaptive"]  # pid learns nothing; mpc@model=truth is a baseline
    e = g["mpc-adaptive"]
    assert (e["known"], e["nominal"], e["cells"]) == ("mpc@model=truth", "mpc", 3)
    assert [r["ratio"] for r in e["ratios"]] == [1.08, 1.5, 1.05]
    assert e["within"] == 2 and e["failed_cells"] == [[2.0, 1.0]]
    assert e["max_ratio"] == 1.5 and e["worst_cell"] == [2.0, 1.0]
    assert e["nominal_loses"] == 2 and e["beats_nominal"] == 2 and e["not_beaten_cells"] == []
    assert mismatch.family("mpc-robust@applied_horizon=0.1") == "mpc" and mismatch.family("fldb") is None
    assert mismatch.family("mpc-robust-adaptive") == "mpc"
    assert e["twin"] is False
    # with its twin in the comparison, the learner is measured against the twin, not the family
    for c, jt in zip(cells, (1.2, 1.0, 2.0)):
        c["mean"]["mpc-adaptive@model=truth"] = jt
    g = mismatch.learning_goal(cells, names + ["mpc-adaptive@model=truth"])
    e = g["mpc-adaptive"]
    assert (e["known"], e["twin"]) == ("mpc-adaptive@model=truth", True)
    assert [r["ratio"] for r in e["ratios"]] == [1.08 / 1.2, 1.5, 1.05]
    assert "mpc-adaptive@model=truth" not in g  # a twin is a baseline, not a learner


def test_a_learner_without_its_own_twin_shares_an_equal_one():
    """``mpc-adaptive`` and its memory variant have one twin (the same MPC, the same state EKF): the
    plain learner is set against the memory learner's twin runs; ``fldb-adaptive``'s twin is
    another controller, so it gets none (and falls back to its family's, if run)."""
    text = ("mpc-adaptive@ekf.relaxation_basis=[0.1,1,10],mpc-adaptive@ekf.relaxation_basis=[0.1,1,10]@model=truth,"
            "mpc-adaptive,fldb-adaptive")
    specs = [grammar.parse_spec(s) for s in grammar.split_specs(text)]
    twin = "mpc-adaptive@ekf.relaxation_basis=[0.1,1,10]@model=truth"
    assert mismatch.shared_twins(specs) == {"mpc-adaptive": twin}
    names = [s.label for s in specs]
    cells = [{"alpha_scale": 1.0, "beta_scale": 1.0,
              "mean": {names[0]: 1.02, twin: 1.0, "mpc-adaptive": 1.3, "fldb-adaptive": 2.0}}]
    g = mismatch.learning_goal(cells, names, twins=mismatch.shared_twins(specs))
    assert (g["mpc-adaptive"]["known"], g["mpc-adaptive"]["twin"]) == (twin, True)
    assert g["mpc-adaptive"]["ratios"][0]["ratio"] == 1.3 and g[names[0]]["ratios"][0]["ratio"] == 1.02
    assert "fldb-adaptive" not in g  # no twin of its own run, none shared, no fldb@model=truth


def test_tiny_mismatch_map_reports_the_learning_goal(tmp_path, capsys):
    """fldb-adaptive beside fldb and fldb@model=truth on 2 x 1 cells: results.json's learning_measured
    equals the ratio of the cells' mean J, the report prints it, and the ratio figure is written."""
    from graspsim.cli import main

    out = tmp_path / "learn"
    argv = ["mismatch", "--alpha-scale", "0.5,2", "--beta-scale", "1", "--seeds", "2",
            "--controllers", "fldb,fldb-adaptive,fldb@model=truth", "--sample-period", "1e-3", "--t-final", "12",
            "--workers", "1", "--no-progress", "--out", str(out)]
    assert main(argv) == 0
    assert (out / "mismatch_learning_measured.png").is_file()
    w, h = _png_size(out / "mismatch_learning_measured.png")
    assert h == round(4.6 * 110) and w >= round(6.5 * 110), (w, h)
    res = json.loads((out / "results.json").read_text())
    g = res["learning_measured"]["fldb-adaptive"]
    for row, cell in zip(g["ratios"], res["cells_measured"]):
        assert row["ratio"] == cell["mean"]["fldb-adaptive"] / cell["mean"]["fldb@model=truth"]
    assert g["within"] == sum(r["ratio"] <= 1.1 for r in g["ratios"])
    text = capsys.readouterr().out
    assert "fldb-adaptive over fldb@model=truth: within 10 % in" in text


def test_cpu_per_run_summarises_each_controllers_runs():
    """Median, mean and max over the runs that have a CPU time (a run that never started has none);
    a controller without any is left out."""
    rows = [{"controller": "a", "cpu_time_s": 1.0}, {"controller": "a", "cpu_time_s": 5.0},
            {"controller": "a", "cpu_time_s": 3.0}, {"controller": "a", "cpu_time_s": None},
            {"controller": "b", "cpu_time_s": 2.0}]
    out = mismatch.cpu_per_run(rows, ["a", "b", "c"])
    assert out == {"a": {"median": 3.0, "mean": 3.0, "max": 5.0, "runs": 3},
                   "b": {"median": 2.0, "mean": 2.0, "max": 2.0, "runs": 1}}
