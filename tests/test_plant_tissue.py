"""The plant's tissue: an n-state plant on both backends, both loop paths.

Truths used: the n-state ODE closed loop against the model's own open-loop RK4 under the
recorded forces (a second integration of the same ODE); a QLV plant with every g_i = 0
against the paper's 2-state plant (the model is then the exponential law exactly);
MuJoCo's RK4 with the states as activations against the ODE's (round-off, the
crosscheck bound 1e-9 m).
"""

import json
import subprocess
import sys

import numpy as np
import pytest

from graspsim import tissues
from graspsim.controllers import make
from graspsim.presets import Scenario
from graspsim.reference import ReferenceSpec
from graspsim.runner import run
from graspsim.tissues import dynamics as D

# 0.4 s at 0.1 ms: a ramp, a hold and a release, 4000 samples (kept short: a plain run is Python)
TINY = ReferenceSpec(hold_start=0.1, hold_end=0.2, ramp_down_end=0.3, corner_width=0.02, t_final=0.4)

MODELS = [
    tissues.make("qlv"),
    tissues.make("kelvin-voigt", c=2.0),
    tissues.make("hunt-crossley"),
    tissues.make("qlv", g=(0.1, 0.2, 0.3), tau=(0.02, 0.3, 3.0)),
]
IDS = [f"{t.model}-{t.n_internal}" for t in MODELS]


def scenario(record, **noise):
    sc = Scenario(reference_spec=TINY, plant_tissue=record)
    return sc.with_noise(3.0, 3.0, seed=7) if noise.get("noisy", True) else sc


@pytest.mark.parametrize("record", MODELS, ids=IDS)
@pytest.mark.parametrize("controller", ["fldb", "pid"])
def test_ode_plain_equals_fast_per_model(record, controller):
    # the same steps compiled or in Python (the plain loop calls the same sample step, njit):
    # equal to a few ulps of the state (1e-15 m, as tests/test_runner.py for the exponential)
    sc = scenario(record)
    fast = run(make(controller), sc, fast=True)
    plain = run(make(controller), sc, fast=False)
    assert fast.x.shape == (sc.n_samples + 1, 2 + record.n_internal)
    np.testing.assert_allclose(fast.x, plain.x, rtol=0, atol=1e-15 * max(1.0, np.abs(fast.x).max()))
    np.testing.assert_allclose(fast.u_applied, plain.u_applied, rtol=1e-12, atol=1e-12)
    assert fast.cost.total == pytest.approx(plain.cost.total, rel=1e-9)


@pytest.mark.parametrize("record", MODELS, ids=IDS)
def test_ode_closed_loop_is_the_models_rk4_under_the_applied_force(record):
    # the loop's plant is the model's n-state ODE: replaying the applied forces through the
    # open-loop RK4 of graspsim.tissues.dynamics gives the same states (same kernel, same
    # order of operations: equal to round-off)
    sc = scenario(record)
    r = run(make("fldb"), sc, fast=True)
    xs = D.simulate(record, r.u_applied, h=sc.conventions.step, mass=sc.tissue.mass,
                    damping=sc.tissue.damping, substeps=sc.conventions.substeps)
    np.testing.assert_allclose(r.x, xs, rtol=0, atol=1e-12)
    assert r.x[:, 0].max() > 0.02  # a real squeeze
    if record.n_internal:
        assert np.abs(r.x[:, 2:]).max() > 0.1  # the states remember newtons


def test_qlv_without_relaxation_is_the_paper_plant():
    # g = 0: G(t) = 1, the force is 1.0 * F_e + 0 * z, the exponential law; the n-state loop
    # then runs the 2-state plant's arithmetic (jaw_acceleration is tissue.acceleration's)
    base = scenario(None)
    qlv = scenario(tissues.make("qlv", g=(0.0,), tau=(1.0,)))
    a, b = run(make("fldb"), base), run(make("fldb"), qlv)
    np.testing.assert_allclose(b.x[:, :2], a.x, rtol=0, atol=1e-15)
    assert b.cost.total == pytest.approx(a.cost.total, rel=1e-12)


def test_exponential_default_unchanged():
    # --tissue exponential is the default plant: the same record, the 2-state fast path
    sc = Scenario(reference_spec=TINY, plant_tissue=tissues.make("exponential"))
    assert sc.plant_tissue is None and sc.n_states == 2
    a = run(make("fldb"), Scenario(reference_spec=TINY))
    b = run(make("fldb"), sc)
    np.testing.assert_array_equal(a.x, b.x)
    assert a.x.shape[1] == 2
    assert a.config["scenario"]["plant_tissue"] == {"model": "exponential", "alpha": 25.0, "beta": 15.0}


def test_controllers_never_see_the_plant_tissue():
    seen = []
    ctrl = make("fldb")
    reset = ctrl.reset

    def spy(scenario):
        seen.append(scenario)
        return reset(scenario)

    ctrl.reset = spy
    r = run(ctrl, scenario(tissues.make("qlv")))
    assert seen and all(s.plant_tissue is None for s in seen)
    assert r.config["scenario"]["plant_tissue"]["model"] == "qlv"  # but the result records it


def test_the_plant_tissue_shares_alpha_and_beta_with_the_scenario():
    from graspsim.errors import ConfigError
    from graspsim.params import TissueParams

    with pytest.raises(ConfigError, match="alpha"):
        Scenario(tissue=TissueParams(alpha=30.0), plant_tissue=tissues.make("qlv"))


def cli(*argv, cwd):
    return subprocess.run([sys.executable, "-m", "graspsim", *argv], capture_output=True, text=True, cwd=cwd)


SHORT = [
    "--hold-start", "0.1", "--hold-end", "0.2", "--ramp-down-end", "0.3", "--corner-width", "0.02", "--t-final", "0.4"
]


def test_cli_tissue_and_its_parameters(tmp_path, capsys):
    from graspsim.cli import main

    assert main(["run", "--json", "--controller", "pid", "--tissue", "qlv", "--tissue-param", "g=0.4,0.1",
                 "--tissue-param", "tau=0.2,2", "--alpha", "30", *SHORT]) == 0
    out = json.loads(capsys.readouterr().out)
    toml = tmp_path / "p.toml"
    toml.write_text('[tissue]\nalpha = 30.0\n[plant.tissue]\nmodel = "qlv"\ng = [0.4, 0.1]\ntau = [0.2, 2.0]\n')
    assert main(["run", "--json", "--controller", "pid", "--config", str(toml), *SHORT]) == 0
    assert json.loads(capsys.readouterr().out)["J"] == out["J"]
    sc = Scenario(reference_spec=TINY, tissue=__import__("graspsim.params").params.TissueParams(alpha=30.0),
                  plant_tissue=tissues.make("qlv", alpha=30.0, g=(0.4, 0.1), tau=(0.2, 2.0)))
    assert run(make("pid"), sc).cost.total == pytest.approx(out["J"], rel=1e-12)


@pytest.mark.parametrize(
    "argv, needle",
    [
        (["--tissue", "jelly"], "jelly"),
        (["--tissue", "qlv", "--tissue-param", "tau=-1,5"], "tau"),
        (["--tissue", "qlv", "--tissue-param", "g=0.7,0.6"], "sum to at most 1"),
        (["--tissue", "kelvin-voigt", "--tissue-param", "tau=1"], "tau"),
        (["--tissue", "kelvin-voigt", "--tissue-param", "k=abc"], "k=abc"),
        (["--tissue", "qlv", "--tissue-param", "alpha=3"], "--alpha"),
        (["--tissue-param", "nokey"], "KEY=VALUE"),
        (["--tissue", "hunt-crossley", "--tissue-param", "k=inf"], "k"),
    ],
)
def test_bad_tissue_input_is_one_line_and_exit_2(argv, needle, tmp_path):
    out = tmp_path / "o"
    proc = cli("run", *argv, "--out", str(out), cwd=tmp_path)
    assert proc.returncode == 2, proc.stderr
    lines = [ln for ln in proc.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and needle in lines[0] and "Traceback" not in lines[0], proc.stderr
    assert proc.stdout == "" and not out.exists() and list(tmp_path.iterdir()) == []


# ----------------------------------------------------------------------------- MuJoCo


@pytest.mark.parametrize("record", MODELS, ids=IDS)
@pytest.mark.parametrize("controller", ["fldb", "pid"])
def test_ode_and_mujoco_closed_loops_agree_per_model(record, controller):
    # MuJoCo's RK4 integrates (p, v, z) with the states as the carrier's activations; the ODE
    # the same tableau: round-off, within the crosscheck bounds (1e-9 m, 1e-8 m/s) and the
    # states within 1e-9 of their unit (N for QLV; measured ~1e-14)
    from graspsim.crosscheck import compare

    a = compare(controller, scenario(record))
    assert a.ok, a
    assert a.internal <= 1e-9
    assert a.applied_force <= 1e-6 and a.cost_rel <= 1e-9


@pytest.mark.parametrize("callback", ["native", "python"])
def test_mujoco_plain_equals_fast_and_records_the_states(callback):
    record = tissues.make("qlv")
    sc = scenario(record)
    opts = {"tissue_callback": callback}
    fast = run(make("fldb"), sc, backend="mujoco", fast=True, plant_options=opts)
    plain = run(make("fldb"), sc, backend="mujoco", fast=False, plant_options=opts)
    ode = run(make("fldb"), sc, backend="ode")
    assert fast.x.shape == plain.x.shape == (sc.n_samples + 1, 4)
    np.testing.assert_allclose(fast.x, plain.x, rtol=0, atol=1e-13)
    np.testing.assert_allclose(fast.x[:, 0], ode.x[:, 0], rtol=0, atol=1e-9)
    np.testing.assert_allclose(fast.x[:, 2:], ode.x[:, 2:], rtol=0, atol=1e-9)
    assert np.abs(fast.x[:, 2:]).max() > 0.1


def test_an_exponential_and_a_qlv_plant_in_one_process():
    # the installed callbacks dispatch on each model's userdata: both plants open at once
    from graspsim.plants.mujoco import MujocoPlant

    base, qlv = scenario(None), scenario(tissues.make("qlv"))
    with MujocoPlant(base) as p, MujocoPlant(qlv) as q:
        p.reset(), q.reset()
        for _ in range(2000):
            p.step(30.0), q.step(30.0)
        xe, xq = p.state, q.state
    ode_e = D.simulate(base.plant_record, np.full(2000, 30.0), h=1e-4, mass=2.0, damping=0.5)[-1]
    ode_q = D.simulate(qlv.plant_record, np.full(2000, 30.0), h=1e-4, mass=2.0, damping=0.5)[-1]
    np.testing.assert_allclose(xe, ode_e, rtol=0, atol=1e-9)
    np.testing.assert_allclose(xq, ode_q, rtol=0, atol=1e-9)
    assert xq[0] > xe[0] + 1e-4  # the relaxing tissue lets the jaw in further


def test_crosscheck_cli_with_a_tissue(capsys):
    from graspsim.cli import main

    assert main(["crosscheck", "--json", "--controllers", "pid", "--tissue", "qlv", *SHORT]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["tissue"]["model"] == "qlv" and out["rows"][0]["ok"]
    assert out["rows"][0]["position"] <= 1e-9 and out["rows"][0]["internal"] <= 1e-9


def test_done_when_qlv_truth_exponential_belief_fldb_on_mujoco(capsys):
    # qlv truth, exponential belief (FLDB mismatched), both backends agree
    from graspsim.cli import main

    argv = ["run", "--tissue", "qlv", "--model-tissue", "exponential", "--controller", "fldb", "--json", *SHORT]
    assert main([*argv, "--backend", "mujoco"]) == 0
    m = json.loads(capsys.readouterr().out)
    assert main([*argv, "--backend", "ode"]) == 0
    o = json.loads(capsys.readouterr().out)
    assert m["J"] == pytest.approx(o["J"], rel=1e-9)
