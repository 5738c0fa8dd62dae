"""The Gymnasium environment graspsim/Grasp-v0: the API, and its return equal to the runner's -J."""

from __future__ import annotations

from dataclasses import replace

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import graspsim.envs  # noqa: F401  (registers graspsim/Grasp-v0)
from graspsim import tissues
from graspsim.controllers.core import laws
from graspsim.controllers.core.base import CompiledLaw, Controller
from graspsim.controllers.core.lawparams import TableParams
from graspsim.envs import ENV_ID, GraspEnv
from graspsim.errors import ConfigError
from graspsim.noise import NoiseSpec
from graspsim.presets import Scenario
from graspsim.runner import run


class Replay(Controller):
    """Plays a given force per sample (the forces an episode applied)."""

    name = "replay"
    has_compiled = True

    def __init__(self, forces) -> None:
        self.forces = np.asarray(forces, dtype=float)

    def reset(self, scenario) -> None:
        self._table = self.forces.reshape(-1, 1).copy()

    def act(self, k, t, y) -> float:
        return float(self.forces[k])

    def compiled(self, k, t, y):
        return CompiledLaw(laws.TABLE, TableParams(), np.zeros(1), self._table, len(self.forces))


def _episode(env, forces_of_step, seed):
    """Run one episode; returns (return, per-sample commanded forces, last info)."""
    obs, info = env.reset(seed=seed)
    assert env.observation_space.contains(obs)
    ret, actions, k = 0.0, [], 0
    while True:
        u = forces_of_step(k, obs)
        obs, r, terminated, truncated, info = env.step(np.array([u]))
        ret += r
        actions.append(u)
        k += 1
        if terminated or truncated:
            return ret, np.repeat(actions, env.unwrapped.steps_per_action)[:env.unwrapped.scenario.n_samples], info


def _wavy(k, obs):
    """A force sequence within the actuator's range: the reference force (normalized entry 4) and a
    wave that never pulls (a tissue without tension, hunt-crossley's, would let the jaw fly off)."""
    return float(np.clip(50.0 * obs[4] + 1.5 * (1.0 + np.sin(0.01 * k)), -50.0, 50.0))


@pytest.mark.parametrize("backend", ["ode", "mujoco"])
@pytest.mark.parametrize("cost_state", ["measured", "true"])
def test_return_equals_minus_J_of_the_runner(backend, cost_state):
    # the same compiled loop steps both, on the same noise draw: the same trajectory; the return
    # sums Eq. 4's terms per step, the runner per term over the run: equal to round-off of a sum
    # of 200,000 positive terms (relative 1e-12)
    env = GraspEnv(backend=backend, input_noise=5, output_noise=5, cost_state=cost_state)
    ret, forces, info = _episode(env, _wavy, seed=3)
    env.close()
    sc = env.scenario
    assert sc.conventions.cost_state == cost_state
    r = run(Replay(forces), sc, backend=backend)
    assert -ret == pytest.approx(r.costs[cost_state].total, rel=1e-12)
    assert info["J"] == pytest.approx(r.costs[cost_state].total, rel=1e-12)
    np.testing.assert_array_equal(env.unwrapped._xs, r.x)


@pytest.mark.parametrize("model", tissues.names())
def test_every_tissue_model_gives_the_runners_J(model):
    env = GraspEnv(tissue=model, input_noise=5, output_noise=5)
    ret, forces, _ = _episode(env, _wavy, seed=1)
    r = run(Replay(forces), env.scenario)
    assert env.scenario.plant_record.model == model
    assert -ret == pytest.approx(r.cost.total, rel=1e-12)


def test_reset_options_change_the_tissue_and_seeds_reproduce():
    env = GraspEnv(input_noise=5, output_noise=5)
    o1, _ = env.reset(seed=11)
    o2, _ = env.reset(seed=11)
    np.testing.assert_array_equal(o1, o2)
    env.reset(seed=11, options={"tissue": tissues.make("qlv")})
    assert env.scenario.plant_record.model == "qlv"
    env.reset(options={"patient": 4})
    assert env.scenario.tissue != Scenario().tissue  # the patient's own jaw
    rnd = GraspEnv(randomize=True)
    drawn = set()
    for s in range(4):
        rnd.reset(seed=s)
        drawn.add(rnd.scenario.tissue)
    assert len(drawn) > 1  # a new tissue per episode
    with pytest.raises(ConfigError, match="allowed: tissue, tissue_params, scenario, patient"):
        env.reset(options={"tisue": "qlv"})


def test_a_benchmark_task_sets_the_scenario():
    env = GraspEnv(task="stiffness", task_cell=0)
    env.reset(seed=0)
    assert (env.scenario.noise.input_pct, env.scenario.noise.output_pct) == (5.0, 5.0)
    assert env.scenario.tissue.alpha != env.scenario.belief.alpha
    with pytest.raises(ConfigError, match="task_cell"):
        GraspEnv(task="stiffness", task_cell=99)


def test_divergence_terminates_with_the_reason():
    env = GraspEnv()
    env.reset(seed=0)
    obs, r, terminated, truncated, info = env.step(np.array([np.nan]))
    assert terminated and not truncated
    assert "non-finite force" in info["divergence"]
    assert np.all(np.isfinite(obs))


def test_check_env_passes():
    check_env(GraspEnv(input_noise=5, output_noise=5), skip_render_check=True)


def test_registered_and_made_by_id():
    env = gym.make(ENV_ID, tissue="qlv", input_noise=1, output_noise=1, preview=5)
    obs, _ = env.reset(seed=0)
    assert obs.shape == (12,) == env.observation_space.shape
    obs, r, *_ = env.step(env.action_space.sample())
    assert r < 0
    env.close()


@pytest.mark.parametrize("mode", ["sync", "async"])
def test_make_vec(mode):
    envs = gym.make_vec(ENV_ID, num_envs=2, vectorization_mode=mode, input_noise=5, output_noise=5)
    try:
        obs, _ = envs.reset(seed=[0, 1])
        assert obs.shape == (2, 17)
        assert not np.array_equal(obs[0], obs[1])  # two noise seeds
        obs, r, term, trunc, _ = envs.step(np.full((2, 1), 20.0))
        assert r.shape == (2,) and np.all(r < 0)
    finally:
        envs.close()


def test_bad_input_is_refused():
    with pytest.raises(ConfigError, match="preview.*longer than the grasp"):
        GraspEnv(preview=30000)
    with pytest.raises(ConfigError, match="control_period.*whole multiple of the sample period"):
        GraspEnv(control_period=2.5e-4 + 1e-5)
    env = GraspEnv()
    env.reset(seed=0)
    with pytest.raises(ConfigError, match=r"action.*shape \(1,\)"):
        env.step(np.array([1.0, 2.0]))
    with pytest.raises(ConfigError, match="cost_state"):
        GraspEnv(cost_state="estimated")


def test_an_action_outside_the_box_is_clipped_to_it():
    a, b = GraspEnv(), GraspEnv()
    a.reset(seed=0)
    b.reset(seed=0)
    ra = a.step(np.array([500.0]))[1]
    rb = b.step(np.array([50.0]))[1]
    assert ra == rb


def test_position_only_measurement_observes_zero_velocity():
    sc = Scenario(noise=NoiseSpec(1, 1))
    sc = replace(sc, conventions=replace(sc.conventions, measurement="position"))
    env = GraspEnv(scenario=sc)
    obs, _ = env.reset(seed=0)
    assert obs[1] == 0.0
