"""The dm_control environment drives the same MuJoCo plant as the runner."""

import numpy as np
import pytest

from controllers import make
from graspsim.errors import ConfigError
from graspsim.plants.env import grasp_environment
from graspsim.presets import Conventions, Scenario
from graspsim.runner import run


def test_environment_steps_like_the_runner(short):
    env = grasp_environment(short)
    try:
        ts = env.reset()
        ff = make("feedforward")
        ff.reset(short)
        positions, k = [], 0
        while not ts.last():
            ts = env.step([ff.act(k, k * 1e-4, np.zeros(2))])
            positions.append(ts.observation["position"][0])
            k += 1
        assert k == short.n_samples
    finally:
        env.close()
    r = run(make("feedforward"), short, backend="mujoco")
    # same model, same callback, same held forces: identical trajectories
    np.testing.assert_array_equal(np.array(positions), r.x[1:, 0])


def test_environment_refuses_a_period_that_is_not_a_multiple_of_the_step(short):
    sc = Scenario(reference_spec=short.reference_spec, conventions=Conventions(sample_period=1e-4))
    with pytest.raises(ConfigError):
        Scenario(reference_spec=sc.reference_spec, conventions=Conventions(sample_period=1e-4, physics_step=3e-5))
