"""Policies as controllers: the linear policy's compiled law, files, callables, and env = runner."""

from __future__ import annotations

import json

import numpy as np
import pytest

from graspsim.controllers import make
from graspsim.controllers.policy.linear import LinearPolicy
from graspsim.controllers.policy.observation import ObservationLayout
from graspsim.envs import GraspEnv
from graspsim.errors import ConfigError
from graspsim.experiments.specs import ControllerSpec
from graspsim.noise import NoiseSpec
from graspsim.presets import Scenario
from graspsim.runner import run

NOISY = Scenario(noise=NoiseSpec(5, 5), seed=2)


def _policy(layout=ObservationLayout()) -> LinearPolicy:
    # the feedforward plus feedback on the position and velocity errors (normalized units)
    w = LinearPolicy.feedforward(layout).weights.copy()
    w[0], w[2] = -0.8, 0.8  # y1, x1r
    w[1], w[3] = -0.05, 0.05  # y2, x2r
    return LinearPolicy(layout, w, 0.0)


@pytest.fixture
def policy_file(tmp_path):
    return str(_policy().save(tmp_path / "policy.json"))


@pytest.mark.parametrize("backend", ["ode", "mujoco"])
def test_environment_and_runner_give_the_same_J_for_a_policy(policy_file, backend):
    # the runner runs the policy as the compiled law LINEAR_POLICY; the environment asks it in
    # Python for every observation it returns: the same observation code, the same numbers
    pol = LinearPolicy.load(policy_file)
    env = GraspEnv(scenario=NOISY, backend=backend)
    obs, _ = env.reset(seed=NOISY.seed)
    ret, done = 0.0, False
    while not done:
        obs, r, term, trunc, _ = env.step(np.array([pol.act(obs, 50.0)]))
        ret += r
        done = term or trunc
    r = run(make("policy", path=policy_file), NOISY, backend=backend)
    assert r.path == "fast"
    assert -ret == pytest.approx(r.cost.total, rel=1e-12)
    np.testing.assert_array_equal(env.unwrapped._us, r.u_cmd)


def test_plain_and_compiled_paths_equal(policy_file):
    """The same law on both paths, to round-off: the plain path's exp is numpy's, which on CPUs
    with AVX-512 is its own SIMD routine, 1 ulp from the libm exp that the compiled loop calls on
    ~5 % of arguments; the closed loop is stable, so the runs stay within 1e-10 relative of each
    other's scale over 200 000 samples (measured 1.2e-13; bit for bit where the two exps agree)."""
    fast = run(make("policy", path=policy_file), NOISY)
    plain = run(make("policy", path=policy_file), NOISY, fast=False)
    np.testing.assert_allclose(fast.u_cmd, plain.u_cmd, rtol=0, atol=1e-10 * np.max(np.abs(plain.u_cmd)))
    for i in range(plain.x.shape[1]):
        np.testing.assert_allclose(fast.x[:, i], plain.x[:, i], rtol=0, atol=1e-10 * np.max(np.abs(plain.x[:, i])))


def test_the_policy_holds_its_force_over_each_control_period(policy_file):
    r = run(make("policy", path=policy_file), NOISY)
    u = r.u_cmd.reshape(-1, 10)  # 1 ms over 0.1 ms samples
    assert np.all(u == u[:, :1])
    assert np.all(np.abs(r.u_cmd) <= 50.0)


def test_a_callable_policy_equals_the_same_linear_policy(tmp_path):
    # u = u_r by a callable and by a file with the one weight on u_r: the same forces (the
    # linear law adds the zero terms of the other weights: equal to round-off)
    ff = run(make("policy", function="policy_functions:feedforward"), NOISY)
    path = LinearPolicy.feedforward(ObservationLayout()).save(tmp_path / "ff.json")
    lin = run(make("policy", path=str(path)), NOISY)
    np.testing.assert_allclose(ff.u_cmd, lin.u_cmd, rtol=1e-14, atol=1e-12)
    assert ff.controller_info["calls"] == NOISY.n_samples // 10


def test_bad_policies_are_refused(tmp_path, policy_file):
    with pytest.raises(ConfigError, match="exactly one of path"):
        make("policy")
    data = json.loads(open(policy_file).read())
    data["layout"]["preview"] = 3  # another layout than the weights were made for
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps(data))
    with pytest.raises(ConfigError, match="signature"):
        make("policy", path=str(bad))
    with pytest.raises(ConfigError, match="existing policy file"):
        make("policy", path=str(tmp_path / "none.json"))
    with pytest.raises(ConfigError, match="the policy file's own"):
        make("policy", path=policy_file, preview=3)
    with pytest.raises(ConfigError, match="weights"):
        LinearPolicy(ObservationLayout(), np.zeros(3))
    with pytest.raises(ConfigError, match=r"shape \(1,\)"):
        run(make("policy", function="policy_functions:two_values"), NOISY)
    with pytest.raises(ConfigError, match="function"):
        make("policy", function="policy_functions:nothing_here")


def test_a_retrained_file_is_another_configuration(tmp_path):
    path = tmp_path / "p.json"
    _policy().save(path)
    a = ControllerSpec("policy", (("path", str(path)),)).identity()
    _policy().with_theta(_policy().theta * 1.01).save(path)
    b = ControllerSpec("policy", (("path", str(path)),)).identity()
    assert a != b and a["name"] == b["name"]
