"""Seconds of whole closed-loop runs: per controller and backend, per tissue law, adaptive, in batches."""

from __future__ import annotations

from dataclasses import replace
from typing import Any

import numpy as np

from graspsim.bench.timing import FEEDBACK, _check_records, _median_time
from graspsim.controllers import make
from graspsim.experiments.runs import run_seeds
from graspsim.experiments.specs import ControllerSpec
from graspsim.presets import Scenario
from graspsim.runner import run


def controller_runs(scenario: Scenario, controllers, *, repeats: int, python_loop: bool = True) -> dict[str, dict]:
    """Seconds per run for each controller: ODE compiled, ODE plain Python, MuJoCo native and Python callback."""
    sc = scenario.with_noise(5.0, 5.0, seed=0)
    out: dict[str, dict] = {"ode_run_s": {}, "python_loop_run_s": {}, "mujoco_run_s": {},
                            "mujoco_python_callback_run_s": {}}
    for name in controllers:
        # the compiled ODE run takes tens of ms: more repeats for a steady median
        out["ode_run_s"][name] = _median_time(lambda: run(make(name), sc, backend="ode"), 4 * repeats,
                                              f"{name} on ode")
        out["mujoco_run_s"][name] = _median_time(lambda: run(make(name), sc, backend="mujoco"), repeats,
                                                 f"{name} on mujoco")
        out["mujoco_python_callback_run_s"][name] = _median_time(
            lambda: run(make(name), sc, backend="mujoco", plant_options={"tissue_callback": "python"}), 1,
            f"{name} on mujoco with the python callback")
        if python_loop:
            out["python_loop_run_s"][name] = _median_time(lambda: run(make(name), sc, backend="ode", fast=False), 1,
                                                          f"{name} on ode, plain loop")
    return out

def mujoco_step_floor(scenario: Scenario) -> float:
    """Seconds for one run's worth of bare ``mj_step`` calls (no callback, no controller), native.

    This is what MuJoCo's RK4 pipeline costs by itself (four full forward passes
    per step): no tissue-force path can make the MuJoCo backend faster than this.
    """
    import mujoco

    from graspsim.controllers.core import laws
    from graspsim.fastloop import segment
    from graspsim.plants import callbacks
    from graspsim.plants.mujoco import load_model
    from graspsim.plants.native import mj_step_address, mujoco_sample_step

    if callbacks.installed() is not None:
        return float("nan")
    model = load_model(scenario)
    data = mujoco.MjData(model)
    n = scenario.n_samples
    z = np.zeros(n)
    table = np.zeros((n, 1))
    # the plant tuple of MujocoPlant.compiled_step on the exponential tissue (no carrier states)
    plant = (mj_step_address(), model._address, data._address, data.ctrl, data.qpos, data.qvel,
             data.actuator_force, 1, data.act, 0)
    seg = segment(mujoco_sample_step, "mujoco", laws.TABLE)

    def go():
        mujoco.mj_resetData(model, data)
        x = np.zeros(2)
        seg(laws.TABLE, z[:1], z[:1], table, 0, n, x, z, z, z, True, 1.0, plant,
            np.zeros((n + 1, 2)), np.zeros((n, 2)), np.zeros(n), np.zeros(n))

    return _median_time(go, 3, "bare mj_step floor")

def ode_step_floor(scenario: Scenario) -> float:
    """Seconds for one run's worth of the ODE plant's compiled RK4 steps under a held force table
    (the ``TABLE`` law, no noise, no controller work): what the compiled loop costs by itself on the
    analytic plant, the ODE backend's floor (its twin of :func:`mujoco_step_floor`)."""
    from graspsim.controllers.core import laws
    from graspsim.fastloop import segment_for
    from graspsim.plants import make_plant

    plant = make_plant("ode", scenario)
    n = scenario.n_samples
    z = np.zeros(n)
    table = np.full((n, 1), 0.5 * scenario.tissue.peak_force)

    def go():
        plant.reset((0.0, 0.0))
        kind, plant_tuple, x = plant.compiled_step()
        seg = segment_for(kind, plant, law=laws.TABLE)
        seg(laws.TABLE, z[:1], z[:1], table, 0, n, x, z, z, z, True, 1.0, plant_tuple,
            np.zeros((n + 1, 2)), np.zeros((n, 2)), np.zeros(n), np.zeros(n))

    return _median_time(go, 5, "bare ODE RK4 floor")


def tissue_runs(scenario: Scenario, *, repeats: int, controller: str = "fldb") -> dict[str, Any]:
    """Seconds per compiled closed-loop run on the 4-state ``qlv`` plant beside the exponential's.

    The target: the 20-s, 0.1-ms run on qlv within 2x the exponential's compiled run,
    on both backends (the controller's belief is the exponential in both).
    """
    from graspsim import tissues

    base = scenario.with_noise(5.0, 5.0, seed=0)
    qlv = replace(base, plant_tissue=tissues.make("qlv", alpha=base.tissue.alpha, beta=base.tissue.beta))
    times = {"exponential": {}, "qlv": {}}
    for label, sc in (("exponential", base), ("qlv", qlv)):
        for backend in ("ode", "mujoco"):
            times[label][backend] = _median_time(lambda: run(make(controller), sc, backend=backend, fast=True), repeats)
    return {
        "tissue_run_s": {**times, "controller": controller},
        "qlv_over_exponential": {b: times["qlv"][b] / times["exponential"][b] for b in ("ode", "mujoco")},
    }

def adaptive_runs(scenario: Scenario, *, repeats: int) -> dict[str, Any]:
    """Seconds per compiled 20-s, 0.1-ms ``fldb-adaptive`` run with the joint EKF (target <= 0.1 s).

    At 5 %/5 % noise on the liver, the model at alpha 25 N against a truth of 60 N (the filter
    learns throughout); beside it the plain ``fldb``'s compiled run on the same scenario, and the
    grid RLS's for comparison.
    """
    sc = replace(scenario.with_noise(5.0, 5.0, seed=0), tissue=replace(scenario.tissue, alpha=60.0),
                 model=replace(scenario.tissue, alpha=25.0))
    out = {}
    for label, name, opts in (("ekf", "fldb-adaptive", {"estimator": "joint_ekf"}),
                              ("rls", "fldb-adaptive", {"estimator": "rls"}),
                              ("fldb", "fldb", {})):
        out[label] = _median_time(lambda: run(make(name, **opts), sc, backend="ode", fast=True), 4 * repeats,
                                  f"{name} {label} on ode")
    return {"adaptive_fldb_run_s": out, "adaptive_fldb_ekf_over_fldb": out["ekf"] / out["fldb"]}

def batch_rates(scenario: Scenario, *, n_seeds: int, workers=(1, 2)) -> dict[str, Any]:
    """Runs per second of PID and FLDB over ``n_seeds`` noise realisations, per worker count."""
    sc = scenario.with_noise(5.0, 5.0)
    rates = {}
    for w in workers:
        def batch():
            for name in FEEDBACK:
                _check_records(run_seeds(ControllerSpec.of(name), sc, range(n_seeds), workers=w),
                               f"batch of {name} on {w} worker(s)")
        seconds = _median_time(batch, 1, f"batch on {w} worker(s)")
        rates[str(w)] = len(FEEDBACK) * n_seeds / seconds
    eff = rates[str(workers[-1])] / (workers[-1] * rates[str(workers[0])]) if len(workers) > 1 else 1.0
    return {"batch_runs_per_s": rates, "batch_scaling_efficiency": eff, "batch_seeds": n_seeds}


class _ProtocolFeedforward:
    """The feedforward behind the public protocol (``act(t, y)``): what an external controller costs."""

    def reset(self, scenario) -> None:
        self.inner = make("feedforward")
        self.inner.reset(scenario)
        self.dt = scenario.conventions.sample_period

    def act(self, t, y):
        return self.inner.act(int(round(t / self.dt)), t, y)


class _ProtocolCompiled(_ProtocolFeedforward):
    """The same, giving the compiled law of a built-in kind (the fast path)."""

    has_compiled = True

    def compiled(self, t, y):
        return self.inner.compiled(int(round(t / self.dt)), t, y)


def protocol_runs(scenario: Scenario, *, repeats: int) -> dict[str, Any]:
    """Seconds per ODE run of an external controller, both ways of the protocol: ``act(t, y)`` at every
    sample in the Python loop, or a compiled law of a built-in kind in the compiled loop (the same
    feedforward forces either way, inside the guard of :mod:`graspsim.controllers.core.plugins`)."""
    from graspsim.controllers.core.plugins import GuardedController

    sc = scenario.with_noise(5.0, 5.0, seed=0)
    act = _median_time(lambda: run(GuardedController(_ProtocolFeedforward(), "protocol-act"), sc), repeats,
                       "protocol act(t, y) on ode")
    comp = _median_time(lambda: run(GuardedController(_ProtocolCompiled(), "protocol-compiled"), sc), 4 * repeats,
                        "protocol compiled law on ode")
    return {"protocol_run_s": {"act": act, "compiled": comp}, "protocol_act_over_compiled": act / comp}


def learning_runs(scenario: Scenario, *, repeats: int) -> dict[str, Any]:
    """The learning agents' costs: one Gymnasium step at the 1-ms control period (10 sample periods
    of the ODE), made by ``gymnasium.make`` (its wrappers included) and bare; and a 20-s grasp of a
    linear policy on the compiled loop (what one ARS rollout costs), with the rollouts per minute
    on 2 threads."""
    import time

    import gymnasium as gym

    import graspsim.envs  # noqa: F401  (registers graspsim/Grasp-v0)
    from graspsim.controllers.policy.controller import PolicyController
    from graspsim.controllers.policy.linear import LinearPolicy
    from graspsim.controllers.policy.observation import ObservationLayout
    from graspsim.envs import ENV_ID

    def per_step(env) -> float:
        env.reset(seed=0)
        action = np.array([20.0])
        steps, t0 = 0, time.perf_counter()
        while True:
            steps += 1
            _, _, term, trunc, _ = env.step(action)
            if term or trunc:
                return (time.perf_counter() - t0) / steps

    made = gym.make(ENV_ID, scenario=scenario.with_noise(5.0, 5.0))
    per_step(made)  # compiles
    wrapped = min(per_step(made) for _ in range(max(repeats, 3)))
    bare = min(per_step(made.unwrapped) for _ in range(max(repeats, 3)))
    made.close()
    policy = LinearPolicy.feedforward(ObservationLayout())
    sc = scenario.with_noise(5.0, 5.0, seed=0)
    rollout = _median_time(lambda: run(PolicyController.of(policy), sc), 4 * repeats, "linear policy on ode")
    from concurrent.futures import ThreadPoolExecutor

    n = 8 * max(repeats, 1)
    with ThreadPoolExecutor(2) as pool:
        t0 = time.perf_counter()
        list(pool.map(lambda _: run(PolicyController.of(policy), sc), range(n)))
        rate = 60.0 * n / (time.perf_counter() - t0)
    return {"env_step_us": {"gym_make": 1e6 * wrapped, "unwrapped": 1e6 * bare},
            "policy_run_s": rollout, "ars_rollouts_per_min_2_threads": rate}
