"""Augmented Random Search on a linear grasp policy.

The method of Mania, Guy and Recht (2018), "Simple random search provides a competitive approach
to reinforcement learning", in its basic form with the top-b directions (their ARS V1-t): at
every iteration,

1. draw N directions delta_i ~ N(0, I) in the policy's parameters theta = (w, b);
2. run theta + nu delta_i and theta - nu delta_i on the same episode (tissue and noise seed);
3. keep the b directions with the largest max(r+, r-);
4. theta <- theta + alpha / (b sigma_R) sum (r+ - r-) delta_i, sigma_R the std of those 2b returns.

Their state normalization (V2) is replaced by the observation's own unit scaling (the layout's
``normalize``). An episode's return is r = -ln J (Eq. 4) rather than -J: the tissues of the
population differ in J by orders of magnitude, and ln J weighs a 10 % gain alike on every one of
them (the scorecard's geometric mean does the same). A run that diverges counts as J = 1
(ln J = 0), far above any grasp that holds.

Every episode is a whole grasp on the compiled loop (the law ``LINEAR_POLICY``), its tissue drawn
from the benchmark's patient population under another seed than the benchmark's own patients (so
the ``patients`` task is held out), at 5 %/5 % noise. Rollouts run in threads: the compiled loop
releases the GIL. The seed fixes everything: the same settings and seed give the same policy.
"""

from __future__ import annotations

import math
from concurrent.futures import ThreadPoolExecutor
from dataclasses import asdict, dataclass, field

import numpy as np

from graspsim.controllers.policy.controller import PolicyController
from graspsim.controllers.policy.linear import LinearPolicy
from graspsim.controllers.policy.observation import ObservationLayout
from graspsim.errors import ConfigError, SimulationDiverged
from graspsim.presets import Scenario

TRAIN_POPULATION_SEED = 7
"""The training tissues' population seed (the benchmark's patients use another: held out)."""
DIVERGED_J = 1.0
"""J counted for a rollout that diverges (ln J = 0; a grasp that holds has J ~ 1e-4..1e-2)."""


@dataclass(frozen=True)
class ARSSettings:
    """The search's settings (Mania et al.'s N, b, alpha, nu) and its episodes."""

    rollouts: int = 2000
    """Training episodes in all (2 N per iteration)."""
    directions: int = 8
    """N, directions per iteration."""
    top: int = 4
    """b, the best directions that make the step."""
    step_size: float = 0.02
    """alpha."""
    exploration: float = 0.02
    """nu, the scale of the parameter perturbations."""
    seed: int = 0
    input_noise: float = 5.0
    output_noise: float = 5.0
    population_size: int = 200
    """Training tissues drawn from the population (with :data:`TRAIN_POPULATION_SEED`)."""
    evaluate_every: int = 5
    """Iterations between evaluations of the current policy for the learning curve."""
    evaluation_episodes: int = 8
    """Fixed (tissue, seed) episodes of each evaluation."""
    threads: int = 2
    """Threads running rollouts (the compiled loop releases the GIL)."""
    layout: ObservationLayout = field(default_factory=ObservationLayout)

    def __post_init__(self) -> None:
        for name in ("rollouts", "directions", "top", "population_size", "evaluate_every", "evaluation_episodes",
                     "threads"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < 1:
                raise ConfigError(name, v, "allowed: a whole number >= 1")
        if self.top > self.directions:
            raise ConfigError("top", self.top, f"allowed: at most directions ({self.directions})")
        if self.rollouts < 2 * self.directions:
            raise ConfigError("rollouts", self.rollouts,
                              f"allowed: at least 2 x directions = {2 * self.directions} (one iteration)")
        for name in ("step_size", "exploration"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ConfigError(name, v, "allowed: a number > 0")

    @property
    def iterations(self) -> int:
        return self.rollouts // (2 * self.directions)

    def as_dict(self) -> dict:
        d = asdict(self)
        d["layout"] = self.layout.as_dict()
        return d


@dataclass
class TrainingResult:
    policy: LinearPolicy
    curve: list[dict]
    """Per evaluation: iteration, rollouts so far, geometric-mean J and divergences on the fixed episodes."""
    rollouts: int
    wall_time_s: float


def _episode(patients, i: int, seed: int, settings: ARSSettings, base: Scenario) -> Scenario:
    return patients[i].scenario(base).with_noise(settings.input_noise, settings.output_noise, seed=seed)


def rollout_cost(policy: LinearPolicy, scenario: Scenario) -> float:
    """J (Eq. 4, the scenario's convention) of ``policy`` on one grasp; :data:`DIVERGED_J` if it diverges."""
    from graspsim.runner import run

    try:
        j = run(PolicyController.of(policy), scenario, fast=True).cost.total
    except SimulationDiverged:
        return DIVERGED_J
    return j if math.isfinite(j) else DIVERGED_J


def train(settings: ARSSettings, *, base: Scenario | None = None, start: LinearPolicy | None = None,
          progress=None, checkpoint=None) -> TrainingResult:
    """Run ARS from ``start`` (default: the static feedforward u = u_r) for ``settings.rollouts`` episodes.

    ``checkpoint``: a file where the search's state (theta, the generator, the curve) is written
    after every iteration; a run of the same settings resumes from it, giving the same policy as
    an uninterrupted run.
    """
    import json
    import os
    import time
    from pathlib import Path

    from graspsim.benchmark.population import population

    t0 = time.perf_counter()
    base = base or Scenario()
    policy = start or LinearPolicy.feedforward(settings.layout)
    if policy.layout != settings.layout:
        raise ConfigError("start", policy.layout.as_dict(), f"allowed: the layout {settings.layout.as_dict()}")
    settings.layout.check(base)
    patients = population(settings.population_size, TRAIN_POPULATION_SEED)
    rng = np.random.default_rng(settings.seed)
    # the learning curve's fixed episodes: the first tissues, seeds beyond any training seed
    evals = [_episode(patients, i % len(patients), 2**30 + i, settings, base)
             for i in range(settings.evaluation_episodes)]
    theta = policy.theta.copy()
    curve: list[dict] = []
    done = 0
    pool = ThreadPoolExecutor(settings.threads)

    def costs(thetas, scenarios):
        return list(pool.map(lambda a: rollout_cost(policy.with_theta(a[0]), a[1]), zip(thetas, scenarios)))

    def evaluate(it: int) -> None:
        js = np.array(costs([theta] * len(evals), evals))
        curve.append({"iteration": it, "rollouts": done, "geomean_J": float(np.exp(np.mean(np.log(js)))),
                      "diverged": int(np.sum(js >= DIVERGED_J))})
        if progress is not None:
            progress(curve[-1])

    key = {"settings": settings.as_dict(), "start": policy.theta.tolist(), "base": base.as_dict()}
    first = 1
    ck = Path(checkpoint) if checkpoint is not None else None
    if ck is not None and ck.exists():
        state = json.loads(ck.read_text())
        if state.get("key") == json.loads(json.dumps(key)):
            theta = np.asarray(state["theta"], dtype=float)
            rng.bit_generator.state = state["rng"]
            curve, done, first = state["curve"], state["rollouts"], state["iteration"] + 1

    def save(it: int) -> None:
        if ck is None:
            return
        tmp = ck.with_name(ck.name + ".tmp")
        tmp.write_text(json.dumps({"key": key, "theta": theta.tolist(), "rng": rng.bit_generator.state,
                                   "curve": curve, "rollouts": done, "iteration": it}))
        os.replace(tmp, ck)

    def due(it: int) -> bool:
        return it % settings.evaluate_every == 0 or it == settings.iterations

    try:
        if first == 1:
            evaluate(0)
        elif due(first - 1) and curve[-1]["iteration"] != first - 1:  # interrupted in its evaluation
            evaluate(first - 1)
            save(first - 1)
        n, b, nu = settings.directions, settings.top, settings.exploration
        for it in range(first, settings.iterations + 1):
            deltas = rng.standard_normal((n, theta.size))
            idx = rng.integers(len(patients), size=n)
            seeds = rng.integers(2**30, size=n)
            eps = [_episode(patients, int(i), int(s), settings, base) for i, s in zip(idx, seeds)]
            js = costs([theta + nu * d for d in deltas] + [theta - nu * d for d in deltas], eps + eps)
            r = -np.log(np.asarray(js))
            r_plus, r_minus = r[:n], r[n:]
            keep = np.argsort(-np.maximum(r_plus, r_minus), kind="stable")[:b]
            sigma = float(np.std(np.r_[r_plus[keep], r_minus[keep]]))
            if sigma > 0:
                theta = theta + settings.step_size / (b * sigma) * ((r_plus[keep] - r_minus[keep]) @ deltas[keep])
            done += 2 * n
            save(it)
            if due(it):
                evaluate(it)
                save(it)
    finally:
        pool.shutdown()
    meta = {"trained_by": "graspsim train (ARS V1-t)", "settings": settings.as_dict(), "rollouts": done,
            "final_geomean_J": curve[-1]["geomean_J"]}
    return TrainingResult(policy.with_theta(theta, **meta), curve, done, time.perf_counter() - t0)
