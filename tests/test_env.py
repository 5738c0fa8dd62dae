"""The dm_control environment drives the same MuJoCo plant as the runner."""

import numpy as np
import pytest

from graspsim.controllers import make
from graspsim.plants import make_plant
from graspsim.plants.env import grasp_environment
from graspsim.presets import Conventions, Scenario
from graspsim.runner import run


def test_environment_steps_like_the_runner(short):
    short = Scenario(reference_spec=short.reference_spec, conventions=Conventions(sample_period=5e-4))
    env = grasp_environment(short)
    try:
        ts = env.reset()
        ff = make("feedforward")
        ff.reset(short)
        positions, k, episode_return = [], 0, 0.0
        while not ts.last():
            ts = env.step([ff.act(k, k * 5e-4, np.zeros(2))])
            positions.append(ts.observation["position"][0])
            episode_return += ts.reward
            k += 1
        assert k == short.n_samples
    finally:
        env.close()
    commanded = Scenario(reference_spec=short.reference_spec,
                         conventions=Conventions(sample_period=5e-4, cost_control="commanded"))
    r = run(make("feedforward"), commanded, backend="mujoco")
    # same model, same callback, same held forces: identical trajectories
    np.testing.assert_array_equal(np.array(positions), r.x[1:, 0])
    # the return is -J by the runner's rectangle rule (true state, commanded force): the same
    # terms summed in another order, so equal to a few ulps of the sum
    assert -episode_return == pytest.approx(r.costs["true"].total, rel=1e-12)


def test_environment_sub_steps_like_the_runner(short):
    # dm_control derives n_sub_steps from control_timestep / physics timestep (compute_n_steps);
    # it must be the scenario's substeps, and the trajectory the runner's, exactly
    sc = Scenario(reference_spec=short.reference_spec, conventions=Conventions(sample_period=1e-3, physics_step=2.5e-4))
    env = grasp_environment(sc)
    try:
        assert env._n_sub_steps == sc.conventions.substeps == 4
        ts = env.reset()
        positions = []
        while not ts.last():
            ts = env.step([25.0])
            positions.append(env.physics.data.qpos[0])
    finally:
        env.close()
    with make_plant("mujoco", sc) as plant:
        plant.reset()
        expected = []
        for _ in range(sc.n_samples):
            plant.step(25.0)
            expected.append(plant.state[0])
    np.testing.assert_array_equal(np.array(positions), np.array(expected))


def test_environment_observes_the_gymnasium_vector(short):
    # the dm_env task builds the Gymnasium environment's observation with the same function; noise
    # free, on the same MuJoCo plant and the same forces, the two vectors agree to the last bit
    from graspsim.envs import GraspEnv

    sc = Scenario(reference_spec=short.reference_spec, conventions=Conventions(sample_period=5e-4))
    dm = grasp_environment(sc)
    gym_env = GraspEnv(scenario=sc, backend="mujoco", control_period=5e-4)
    try:
        ts = dm.reset()
        obs, _ = gym_env.reset(seed=0)
        np.testing.assert_array_equal(ts.observation["observation"], obs)
        for k in range(200):
            u = 20.0 + 5.0 * np.sin(0.05 * k)
            ts = dm.step([u])
            obs, *_ = gym_env.step(np.array([u]))
            np.testing.assert_array_equal(ts.observation["observation"], obs)
    finally:
        dm.close()
        gym_env.close()
