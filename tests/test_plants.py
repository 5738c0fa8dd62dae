"""The two backends: held-force physics against independent truths and against each other."""

import mujoco
import numpy as np
import pytest
from scipy import signal

from graspsim.controllers import make
from graspsim.crosscheck import POSITION_TOLERANCE, VELOCITY_TOLERANCE, compare
from graspsim.errors import ConfigError, GraspsimError
from graspsim.plants import callbacks, make_plant
from graspsim.plants.mujoco import MujocoPlant, load_model
from graspsim.presets import Conventions, Scenario
from graspsim.tissues import exponential as tissue


@pytest.mark.parametrize("backend", ["ode", "mujoco"])
def test_holding_the_steady_input_keeps_the_jaw_still(backend, paper):
    # u = u_r(p*) is an equilibrium of Eq. 1: only round-off may move the jaw (20 000 steps)
    t = paper.tissue
    p_star = 0.04
    u = float(tissue.steady_input(p_star, t.alpha, t.beta))
    with make_plant(backend, paper) as plant:
        plant.reset((p_star, 0.0))
        for _ in range(20_000):
            plant.step(u)
        x = plant.state
    assert abs(x[0] - p_star) < 1e-14 and abs(x[1]) < 1e-12


@pytest.mark.parametrize("backend", ["ode", "mujoco"])
def test_small_motions_match_the_linearised_system(backend, paper):
    # About p0, x' = A x + B u (tissue.linearization). With |dp| <= 2e-5 m the neglected
    # force term beta k dp^2 / 2 changes dp by a relative beta |dp| / 2 ~ 1.5e-4; RK4 at
    # 0.1 ms adds (w h)^4 ~ 1e-11. lsim is exact for a held input. Bound: 5e-4 relative.
    t = paper.tissue
    p0 = 0.0462
    u0 = float(tissue.steady_input(p0, t.alpha, t.beta))
    A, B = tissue.linearization(p0, t)
    n, dt = 20000, paper.conventions.sample_period
    time = np.arange(n + 1) * dt
    # 1 Hz, below the 3.1 Hz resonance sqrt(k/m)/2pi: peak response ~ 0.01 N / k = 1.3e-5 m
    du = 0.01 * np.sin(2 * np.pi * 1.0 * time[:-1])
    with make_plant(backend, paper) as plant:
        plant.reset((p0, 0.0))
        xs = [plant.state]
        for k_ in range(n):
            plant.step(u0 + du[k_])
            xs.append(plant.state)
    xs = np.array(xs)
    sys = signal.StateSpace(A, B, np.eye(2), np.zeros((2, 1))).to_discrete(dt, method="zoh")
    _, y_lin, _ = signal.dlsim(sys, np.append(du, 0.0)[:, None], t=time, x0=[0.0, 0.0])
    dp = xs[:, 0] - p0
    scale = np.max(np.abs(y_lin[:, 0]))
    assert 5e-6 < scale < 2e-5
    assert np.max(np.abs(dp - y_lin[:, 0])) < 5e-4 * scale


def test_crosscheck_ode_against_mujoco_over_20s(paper):
    # both are classical RK4 at 0.1 ms with the tissue force at every stage: round-off only
    a = compare("feedforward", paper.with_noise(5.0, 5.0, seed=2))
    assert a.position < POSITION_TOLERANCE and a.velocity < VELOCITY_TOLERANCE
    assert a.applied_force < 1e-9


def test_python_and_native_callbacks_agree(short):
    # the same force law evaluated by Python (numpy's exp) or by the compiled callback (libm's
    # exp): the two differ by an ulp now and then, which 20 000 steps carry to ~1e-15; 1e-12 bounds
    # that with room while any real difference (a wrong sign, a missed stage) is >= 1e-6
    from graspsim.runner import run

    sc = short.with_noise(5.0, 0.0, seed=1)
    py = run(make("feedforward"), sc, backend="mujoco", plant_options={"tissue_callback": "python"})
    native = run(make("feedforward"), sc, backend="mujoco", plant_options={"tissue_callback": "native"})
    assert py.config["tissue_callback"] == "python" and native.config["tissue_callback"] == "native"
    np.testing.assert_allclose(py.x, native.x, rtol=0, atol=1e-12)


def test_qfrc_applied_would_be_wrong_for_the_stiff_spring(short):
    # Why the callback: the same force held through the RK4 stages (qfrc_applied) is a
    # first-order splitting and departs from the ODE by far more than round-off.
    from graspsim.runner import run

    ode = run(make("feedforward"), short, backend="ode")
    model = load_model(short)
    data = mujoco.MjData(model)
    ctl = make("feedforward")
    ctl.reset(short)
    x1 = []
    for k in range(short.n_samples):
        data.qfrc_applied[0] = -tissue.tissue_force(data.qpos[0], 25.0, 15.0)
        data.ctrl[0] = ctl.act(k, 0.0, np.zeros(2))
        mujoco.mj_step(model, data)
        x1.append(data.qpos[0])
    assert np.max(np.abs(np.array(x1) - ode.x[1:, 0])) > 1e3 * POSITION_TOLERANCE


def test_actuator_limit_is_the_same_on_both_backends(short):
    for backend in ("ode", "mujoco"):
        with make_plant(backend, short) as plant:
            plant.reset()
            assert plant.step(80.0) == 50.0
            assert plant.step(-80.0) == -50.0
            assert plant.step(10.0) == 10.0


def test_two_models_in_one_process_keep_their_own_tissue(short):
    stiff = Scenario(tissue=type(short.tissue)(alpha=50.0), reference_spec=short.reference_spec)
    a, b = MujocoPlant(short), MujocoPlant(stiff)
    try:
        a.reset(), b.reset()
        for _ in range(2000):
            a.step(25.0), b.step(25.0)
        with make_plant("ode", short) as oa, make_plant("ode", stiff) as ob:
            oa.reset(), ob.reset()
            for _ in range(2000):
                oa.step(25.0), ob.step(25.0)
            assert abs(a.state[0] - oa.state[0]) < 1e-14
            assert abs(b.state[0] - ob.state[0]) < 1e-14
            assert abs(a.state[0] - b.state[0]) > 1e-3
    finally:
        a.close(), b.close()
    assert callbacks.installed() is None and mujoco.get_mjcb_passive() is None


def test_callback_kinds_do_not_mix(short):
    a = MujocoPlant(short, tissue_callback="native")
    try:
        with pytest.raises(GraspsimError, match="in use"):
            MujocoPlant(short, tissue_callback="python")
    finally:
        a.close()


def test_physics_step_must_divide_the_period():
    with pytest.raises(ConfigError, match="physics_step"):
        Conventions(sample_period=1e-4, physics_step=3e-5)
    assert Conventions(sample_period=1e-3, physics_step=2.5e-4).substeps == 4


def test_substeps_agree_between_backends(short):
    sc = Scenario(reference_spec=short.reference_spec, conventions=Conventions(sample_period=1e-3, physics_step=2.5e-4))
    a = compare("feedforward", sc.with_noise(5.0, 0.0, seed=4))
    assert a.position < POSITION_TOLERANCE


def test_mjcf_errors_name_the_file(tmp_path, short):
    with pytest.raises(ConfigError, match="existing MJCF"):
        load_model(short, tmp_path / "missing.xml")
    bad = tmp_path / "bad.xml"
    bad.write_text("<mujoco><worldbody>")
    with pytest.raises(ConfigError, match="valid MJCF"):
        load_model(short, bad)
    two = tmp_path / "two.xml"
    two.write_text('<mujoco><worldbody><body><joint type="slide"/><joint type="hinge"/>'
                   '<inertial pos="0 0 0" mass="1" diaginertia="1 1 1"/></body></worldbody></mujoco>')
    with pytest.raises(ConfigError, match="exactly one slide joint"):
        load_model(short, two)


def test_model_carries_the_paper_physics(paper):
    m = load_model(paper)
    assert m.opt.integrator == mujoco.mjtIntegrator.mjINT_RK4
    assert m.opt.timestep == 1e-4 and np.all(m.opt.gravity == 0)
    assert m.body_mass[1] == 2.0 and m.dof_damping[0] == 0.5
    assert list(m.actuator_forcerange[0]) == [-50.0, 50.0] and m.actuator_forcelimited[0]
