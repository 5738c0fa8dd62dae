"""The controllers may believe any tissue model: scenario, CLI, FLDB, the n-state EKF."""

from __future__ import annotations

import json

import numpy as np
import pytest
import scipy.signal as signal
from conftest import SHORT_REFERENCE

from graspsim import tissues
from graspsim.controllers import make
from graspsim.controllers.core import laws
from graspsim.controllers.estimation.state_ekf import (
    N_STATE,
    EKFSettings,
    ExtendedKalmanFilter,
    ExtendedKalmanFilterN,
    ekf_n_layout,
    estimator,
)
from graspsim.controllers.feedback.fldb import deadbeat_coefficients
from graspsim.errors import ConfigError
from graspsim.params import TissueParams
from graspsim.presets import Conventions, Scenario
from graspsim.reference import ReferenceSpec
from graspsim.runner import run

QLV = tissues.make("qlv")
KV = tissues.make("kelvin-voigt", k=400.0, c=2.0)
HC = tissues.make("hunt-crossley")
MODELS = {"qlv": QLV, "kelvin-voigt": KV, "hunt-crossley": HC}
TINY = ReferenceSpec(hold_start=0.2, hold_end=0.3, ramp_down_end=0.5, corner_width=0.05, t_final=0.6)
"""A 0.6-s grasp: the plain path of an n-state law runs ~1 ms a sample in Python."""


# ------------------------------------------------------------------ scenario
def test_belief_record_defaults_to_the_exponential_of_the_belief():
    s = Scenario(model=TissueParams(alpha=30.0))
    assert s.model_tissue is None and s.belief_record == tissues.make("exponential", alpha=30.0, beta=15.0)
    assert Scenario(model_tissue=tissues.make("exponential")).model_tissue is None  # the paper's 2-state path
    q = Scenario(model_tissue=QLV)
    assert q.belief_record is QLV and q.mismatched and q.for_controllers().model_tissue is QLV
    assert not Scenario(plant_tissue=QLV, model_tissue=QLV).mismatched
    with pytest.raises(ConfigError) as exc:  # alpha of a model that has one is the belief's
        Scenario(model=TissueParams(alpha=30.0), model_tissue=QLV)
    assert exc.value.field == "model.tissue.qlv.alpha" and "--model-alpha" in exc.value.allowed


def test_the_belief_record_is_in_the_record_and_the_store_key():
    from graspsim.experiments.sweep import ControllerSpec, SweepPlan

    a, b = Scenario(), Scenario(model_tissue=QLV)
    assert a.as_dict()["model_tissue"] == {"model": "exponential", "alpha": 25.0, "beta": 15.0}
    assert b.as_dict()["model_tissue"]["model"] == "qlv" and b.as_dict()["plant_tissue"]["model"] == "exponential"
    spec = (ControllerSpec.of("pid"),)
    assert SweepPlan(spec, a, ((0.0, 0.0),), (0,)).keys() != SweepPlan(spec, b, ((0.0, 0.0),), (0,)).keys()


# ------------------------------------------------------------------ CLI
def test_cli_model_tissue_flags_and_toml(tmp_path):
    from graspsim.cli import build_parser
    from graspsim.commands.common import scenario_from_args

    p = build_parser()
    s = scenario_from_args(p.parse_args(["run", "--model-tissue", "qlv", "--model-param", "tau=1,10",
                                         "--model-alpha", "30"]))
    assert s.model_tissue == tissues.make("qlv", alpha=30.0, tau=(1.0, 10.0)) and s.plant_tissue is None
    s = scenario_from_args(p.parse_args(["run", "--model-tissue", "kelvin-voigt", "--model-param", "k=500",
                                         "--tissue", "qlv"]))
    assert s.model_tissue == tissues.make("kelvin-voigt", k=500.0) and s.plant_tissue == QLV
    cfg = tmp_path / "c.toml"
    cfg.write_text('[model.tissue]\nmodel = "qlv"\ng = [0.4]\ntau = [2.0]\nmass = 3.0\n')
    s = scenario_from_args(p.parse_args(["run", "--config", str(cfg)]))
    assert s.model_tissue == tissues.make("qlv", g=(0.4,), tau=(2.0,)) and s.belief.mass == 3.0
    s = scenario_from_args(p.parse_args(["run", "--config", str(cfg), "--model-tissue", "hunt-crossley"]))
    assert s.model_tissue == HC  # another law than the file's: the file's parameters do not apply


@pytest.mark.parametrize("argv,needle", [
    (["--model-tissue", "nonsense"], "--model-tissue: got 'nonsense'; allowed: exponential, kelvin-voigt"),
    (["--model-tissue", "kelvin-voigt", "--model-param", "tau=1"], "allowed: a parameter of kelvin-voigt: k, c"),
    (["--model-tissue", "qlv", "--model-param", "tau=0,5"], "model.tissue.qlv.tau[0]: got 0.0"),
    (["--model-tissue", "qlv", "--model-param", "g=0.7,0.6"], "sum to at most 1"),
    (["--model-tissue", "qlv", "--model-param", "alpha=3"], "alpha and beta are --model-alpha"),
    (["--model-param", "k=3"], "allowed: a parameter of exponential: none"),
    (["--model-tissue", "kelvin-voigt", "--model-param", "k=x"], "--model-param: got 'k=x'"),
    # OLOPT and MPC plan on any model whose second derivatives are finite at rest (transcription)
    (["--model-tissue", "hunt-crossley", "--controller", "olopt"],
     "--model-tissue: got 'hunt-crossley'; allowed: a model twice differentiable at rest"),
    (["--model-tissue", "hunt-crossley", "--controller", "mpc"], "hunt-crossley needs n >= 2"),
    (["--model-tissue", "hunt-crossley", "--controller", "mpc_rti"], "hunt-crossley needs n >= 2"),
    (["--model-tissue", "qlv", "--controller", "fldb-adaptive"], "allowed: exponential for fldb-adaptive"),
])
def test_bad_belief_input_is_one_line_and_exit_2(argv, needle, tmp_path, capsys):
    from graspsim.cli import main

    out = tmp_path / "o.json"
    assert main(["run", "--t-final", "2", "--hold-start", "0.5", "--hold-end", "1", "--ramp-down-end", "1.5",
                 "--corner-width", "0.1", "--json", "--out", str(out), *argv]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and needle in err[0], err
    assert not out.exists()


# ------------------------------------------------------------------ FLDB
@pytest.mark.parametrize("name", list(MODELS))
def test_fldb_tissue_law_plain_equals_compiled(name):
    """The FLDB_TISSUE law compiled and in Python (tests/test_runner.py's bound: 1e-12 of the scale,
    numba's FMA contraction and exp against numpy's), under 5 % / 5 % noise, belief = truth."""
    rec = MODELS[name]
    sc = Scenario(plant_tissue=rec, model_tissue=rec, reference_spec=TINY).with_noise(5.0, 5.0, seed=3)
    fast, plain = run(make("fldb"), sc, fast=True), run(make("fldb"), sc, fast=False)
    assert fast.config["controller"]["name"] == "fldb"
    rel = 1e-12
    assert np.max(np.abs(fast.x - plain.x)) <= rel * np.max(np.abs(fast.x))
    assert np.max(np.abs(fast.u_cmd - plain.u_cmd)) <= rel * np.max(np.abs(fast.u_cmd))
    assert fast.cost.total == pytest.approx(plain.cost.total, rel=rel)


def _t_of_s_error(record, dt):
    sc = Scenario(plant_tissue=record, model_tissue=record, reference_spec=SHORT_REFERENCE,
                  conventions=Conventions(sample_period=dt))
    c = make("fldb")
    r = run(c, sc)
    assert np.max(np.abs(r.u_applied)) < sc.tissue.peak_force  # unsaturated: Eq. 9 applies
    a1, a2, a3 = deadbeat_coefficients(0.1)
    _, y, _ = signal.lsim(signal.lti([a3], [1.0, -a2, -a1]), r.x_ref[:, 0], r.t)
    return np.max(np.abs(r.x[:, 0] - y)), c, r


@pytest.mark.parametrize("name", list(MODELS))
def test_fldb_with_the_right_model_follows_T_of_s(name):
    """With the model = the truth, noise-free FLDB follows T(s) of Eq. 10 as on the exponential.

    The observer z_hat is the plant's own RK4 step (one physics step per sample), so it is the
    tissue's z to round-off (checked at the end of the run, 1e-9 of |z|) and the inversion is
    exact at every sample: what is left is the O(dt) error of holding the force over the period,
    as on the exponential (tests/test_fldb.py, 1 um on the paper's grasp). Bound: < 2e-6 m on this
    2-s grasp with 0.1-s corners and first order, doubling dt doubles it (2 +- 0.15).
    A wrong model (the exponential on this truth) misses T(s) by far more (below).
    """
    rec = MODELS[name]
    e1, c, r = _t_of_s_error(rec, 1e-4)
    e2, _, _ = _t_of_s_error(rec, 2e-4)
    print(f"\n{name}: FLDB vs T(s) {e1:.3e} m at 0.1 ms, {e2:.3e} m at 0.2 ms")
    assert e1 < 2e-6
    assert 1.85 < e2 / e1 < 2.15
    if rec.n_internal:
        z_true, z_hat = r.x[-1, 2:], c._state[: rec.n_internal]
        np.testing.assert_allclose(z_hat, z_true, rtol=1e-9, atol=1e-9 * np.max(np.abs(r.x[:, 2:])))


def test_fldb_on_qlv_with_an_exponential_belief_misses_T_of_s():
    sc = Scenario(plant_tissue=QLV, reference_spec=SHORT_REFERENCE)
    r = run(make("fldb"), sc)
    a1, a2, a3 = deadbeat_coefficients(0.1)
    _, y, _ = signal.lsim(signal.lti([a3], [1.0, -a2, -a1]), r.x_ref[:, 0], r.t)
    assert np.max(np.abs(r.x[:, 0] - y)) > 1e-4


# ------------------------------------------------------------------ the n-state EKF
@pytest.fixture(scope="module")
def noisy_exponential():
    sc = Scenario(reference_spec=TINY).with_noise(2.0, 5.0, seed=7)
    return sc, run(make("feedforward"), sc)


@pytest.mark.parametrize("use_velocity", [False, True])
def test_generic_ekf_on_the_exponential_is_the_specialised_one(noisy_exponential, use_velocity):
    """The n-state filter on the exponential law against the 2-state filter over a noisy record,
    correcting with the position alone and with the measured velocity too.

    Same mean (the model's RK4 is the paper's RK4 in the same arithmetic), same transition up to
    the central difference of dF/dx1 (truncation (beta h)^2/6 ~ 4e-11 and round-off ~1e-11
    relative at h = 1e-6 m), same correction: the estimates and covariances agree to 1e-9 relative
    of their scale over 6000 samples (measured: ~1e-12).
    """
    sc, r = noisy_exponential
    st = EKFSettings(use_velocity=use_velocity)
    ref, gen = ExtendedKalmanFilter(sc, st), ExtendedKalmanFilterN(sc, st)
    assert gen.nx == 2 and gen.state.shape == (ekf_n_layout(2),)
    xs_r, xs_g, P_r, P_g = [], [], [], []
    for k in range(len(r.u_cmd)):
        xs_r.append(ref.update(r.y[k, 0], r.u_cmd[k], r.y[k, 1]))
        P_r.append(ref.covariance)
        xs_g.append(gen.update(r.y[k, 0], r.u_cmd[k], r.y[k, 1]))
        P_g.append(gen.covariance)
    xs_r, xs_g, P_r, P_g = map(np.array, (xs_r, xs_g, P_r, P_g))
    for a, b in ((xs_r, xs_g), (P_r, P_g)):
        scale = np.max(np.abs(a), axis=0)
        assert np.all(np.abs(a - b) <= 1e-9 * scale)
    assert np.max(np.abs(xs_r[:, 0] - r.x[:-1, 0])) < 0.2 * 0.05 * sc.tissue.max_position  # it filtered


def test_n_state_ekf_on_qlv_tracks_the_state_and_the_memory():
    """QLV truth = belief, open loop under 2 % input and 5 % output noise: the filter's position
    error is far below the measurement noise (sigma_p = 3.7 mm), and its estimate of the tissue's
    memory z follows the plant's to a few % of max|z| (the filter sees z only through x1)."""
    sc = Scenario(plant_tissue=QLV, model_tissue=QLV, reference_spec=SHORT_REFERENCE).with_noise(2.0, 5.0, seed=4)
    r = run(make("feedforward"), sc)
    ekf = ExtendedKalmanFilterN(sc)
    assert ekf.nx == 4
    xs = np.array([ekf.update(r.y[k, 0], r.u_cmd[k]) for k in range(len(r.u_cmd))])
    sp = 0.05 * sc.tissue.max_position
    assert np.sqrt(np.mean((xs[:, 0] - r.x[:-1, 0]) ** 2)) < 0.15 * sp
    zmax = np.max(np.abs(r.x[:, 2:]))
    assert np.max(np.abs(xs[:, 2:] - r.x[:-1, 2:])) < 0.05 * zmax
    P = ekf.covariance
    assert np.allclose(P, P.T) and np.all(np.linalg.eigvalsh(P) > 0)


def test_compiled_n_state_ekf_law_runs_the_same_filter():
    """TABLE_EKF_TISSUE in the compiled loop against the Python filter on the measurements and
    commands that loop recorded: the same functions compiled and plain, 1e-12 relative."""
    from graspsim.fastloop import OK, segment_for
    from graspsim.plants import make_plant

    sc = Scenario(plant_tissue=QLV, model_tissue=QLV, reference_spec=TINY).with_noise(2.0, 5.0, seed=4)
    r = run(make("feedforward"), sc)
    kind, params, state, _ = estimator(sc, EKFSettings())
    assert kind == laws.TABLE_EKF_TISSUE
    n = len(r.u_cmd)
    table = np.ascontiguousarray(r.u_cmd[:, None])
    plant = make_plant("ode", sc)
    plant.reset((0.0, 0.0))
    pkind, plant_tuple, x = plant.compiled_step()
    xs, ys, us, uas = np.zeros((n + 1, 4)), np.zeros((n, 2)), np.zeros(n), np.zeros(n)
    status = segment_for(pkind, plant, law=kind)(kind, params, state, table, 0, n, x, r.noise.input, r.noise.position,
                                       r.noise.velocity, True, 1.0, plant_tuple, xs, ys, us, uas)
    assert status == OK
    ekf = ExtendedKalmanFilterN(sc)
    for k in range(n):
        ekf.update(ys[k, 0], us[k], ys[k, 1])
    m = ekf.nx + ekf.nx**2
    np.testing.assert_allclose(state[:m], ekf.state[:m], rtol=1e-12, atol=1e-12 * np.max(np.abs(ekf.state[:m])))
    assert np.max(np.abs(state[2:4])) > 1.0  # the filter's memory moved


def test_estimator_keeps_the_specialised_filter_for_the_exponential():
    kind, params, state, _ = estimator(Scenario(), EKFSettings())
    assert kind == laws.TABLE_EKF and state.shape == (N_STATE,)  # the 2-state layout, not the n-state one


# ------------------------------------------------------------------ done-when
def test_done_when_qlv_truth_qlv_belief_fldb_mujoco_agrees_with_ode(capsys):
    from graspsim.cli import main

    short = ["--t-final", "2", "--hold-start", "0.5", "--hold-end", "1", "--ramp-down-end", "1.5",
             "--corner-width", "0.1"]
    out = {}
    for backend in ("mujoco", "ode"):
        argv = ["run", "--tissue", "qlv", "--model-tissue", "qlv", "--controller", "fldb", "--backend", backend,
                "--json", *short]
        assert main(argv) == 0
        out[backend] = json.loads(capsys.readouterr().out)
    assert out["mujoco"]["model_tissue"] == out["ode"]["model_tissue"] == QLV.to_dict()
    assert out["ode"]["cost"]["total"] == pytest.approx(out["mujoco"]["cost"]["total"], rel=1e-9)
