"""PSO (graspsim/tuning/pso.py, graspsim/tuning/pid.py).

Known minima, determinism, bounds, failures; PID tuning on tiny budgets.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from graspsim.errors import ConfigError
from graspsim.presets import Scenario
from graspsim.tuning import compare_pso_grid, grid_search_pid, tune_pid
from graspsim.tuning.pso import PSOOptions, Status, minimize

SHIFT = np.array([0.3, -0.7, 1.2])


def sphere(X):
    return np.sum((X - SHIFT) ** 2, axis=1)


def rosenbrock(X):
    return (1.0 - X[:, 0]) ** 2 + 100.0 * (X[:, 1] - X[:, 0] ** 2) ** 2


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_finds_the_shifted_sphere_minimum(seed):
    """3-D sphere, minimum 0 at SHIFT; 20 x 100 evaluations reach ~1e-7 in x on every seed
    tried (0-9), so 1e-4 leaves a wide margin and still fails a swarm that does not converge."""
    best, trace = minimize(sphere, [(-2.0, 2.0)] * 3, rng=np.random.default_rng(seed),
                           n_particles=20, iterations=100)
    assert np.max(np.abs(np.array(best.x) - SHIFT)) < 1e-4
    assert best.f < 1e-8
    assert best.status is Status.MAX_ITERATIONS
    assert best.n_evaluations == 20 * 101 == trace[-1].n_evaluations
    assert [r.iteration for r in trace] == list(range(101))
    assert all(a.best_f >= b.best_f for a, b in zip(trace, trace[1:]))  # the best never worsens


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_finds_the_rosenbrock_minimum(seed):
    """2-D Rosenbrock, minimum 0 at (1, 1) at the end of a curved valley; 30 x 200 evaluations
    reach ~1e-4 in x; tolerance 1e-2 in x (f < 1e-4)."""
    best, _ = minimize(rosenbrock, [(-2.0, 2.0)] * 2, rng=np.random.default_rng(seed),
                       n_particles=30, iterations=200)
    assert np.max(np.abs(np.array(best.x) - 1.0)) < 1e-2
    assert best.f < 1e-4


def test_same_seed_same_trace_other_seed_other_trace():
    run = lambda s: minimize(rosenbrock, [(-2.0, 2.0)] * 2, rng=np.random.default_rng(s),  # noqa: E731
                             n_particles=10, iterations=15)
    a, b, c = run(5), run(5), run(6)
    assert a == b  # frozen records: exact equality of every float
    assert a[1] != c[1] and a[0].x != c[0].x


@pytest.mark.parametrize("boundary", ["reflect", "clip"])
def test_candidates_stay_in_bounds(boundary):
    """The minimum (SHIFT) lies outside the box on two axes: the swarm must press on the
    bounds without ever evaluating outside them, and end near the constrained minimum
    (0.3, 0, 1) (12 x 100 evaluations give ~1e-3 with reflection, which bounces off the
    bound; tolerance 1e-2)."""
    lo, hi = np.array([-1.0, 0.0, -1.0]), np.array([1.0, 1.0, 1.0])
    seen = []

    def cost(X):
        seen.append(X.copy())
        return sphere(X)

    best, _ = minimize(cost, np.stack([lo, hi], axis=1), rng=np.random.default_rng(0),
                       n_particles=12, iterations=100, options=PSOOptions(boundary=boundary))
    allx = np.concatenate(seen)
    assert np.all(allx >= lo) and np.all(allx <= hi)
    np.testing.assert_allclose(best.x, [0.3, 0.0, 1.0], atol=1e-2)


def test_failed_candidates_cost_inf_and_never_nan():
    def cost(X):
        f = sphere(X)
        f[X[:, 0] > 0.0] = np.nan  # "diverged" half of the box
        return f

    best, trace = minimize(cost, [(-2.0, 2.0)] * 3, rng=np.random.default_rng(1),
                           n_particles=10, iterations=30)
    assert math.isfinite(best.f) and best.x[0] <= 0.0
    assert all(not math.isnan(r.mean_f) and not math.isnan(r.best_f) for r in trace)
    assert any(r.n_infinite > 0 for r in trace)

    best, trace = minimize(lambda X: np.full(len(X), np.nan), [(0.0, 1.0)], rng=np.random.default_rng(0),
                           n_particles=3, iterations=2)
    assert best.status is Status.NO_FINITE_COST and best.f == math.inf
    assert trace[-1].mean_f == math.inf


def test_stagnation_stops_early():
    best, trace = minimize(lambda X: np.zeros(len(X)), [(0.0, 1.0)] * 2, rng=np.random.default_rng(0),
                           n_particles=4, iterations=50, options=PSOOptions(ftol=1e-6, patience=3))
    assert best.status is Status.STAGNATED and len(trace) == 4 and best.n_evaluations == 16


def test_bad_arguments_are_refused():
    with pytest.raises(ConfigError):
        minimize(sphere, [(1.0, 0.0)], rng=np.random.default_rng(0))
    with pytest.raises(ConfigError):
        minimize(sphere, [(0.0, 1.0)], rng=np.random.default_rng(0), n_particles=0)
    with pytest.raises(ConfigError) as exc:
        PSOOptions(boundary="wrap")
    assert exc.value.field == "pso.boundary"


# --- PID tuning on tiny budgets: 1 ms period (20 000 samples, ~10 ms a run) -------------------

TINY = dict(bounds=((300.0, 1500.0), (1000.0, 5000.0), (2.0, 20.0)), sample_period=1e-3)


def test_tune_pid_tiny_budget_is_finite_in_bounds_and_reproducible():
    sc = Scenario()
    a = tune_pid(sc, seed=3, n_particles=4, iterations=2, **TINY)
    b = tune_pid(sc, seed=3, n_particles=4, iterations=2, **TINY)
    c = tune_pid(sc, seed=4, n_particles=4, iterations=2, **TINY)
    assert math.isfinite(a.cost) and a.cost > 0.0
    assert a.n_evaluations == 12 and a.method == "pso"
    g = a.gains.as_array()
    lo, hi = np.array(TINY["bounds"]).T
    assert np.all(g >= lo) and np.all(g <= hi)
    assert (a.gains, a.cost, a.trace) == (b.gains, b.cost, b.trace)  # same seed: equal
    assert a.gains != c.gains
    assert a.config["sample_period"] == 1e-3 and a.config["noise"]["input_pct"] == 1.0


def test_swarm_batch_on_two_threads_gives_the_same_tuning():
    # the batch is evaluated in parallel, each candidate on the same noise: order-free, equal
    sc = Scenario()
    a = tune_pid(sc, seed=5, n_particles=4, iterations=1, workers=1, **TINY)
    b = tune_pid(sc, seed=5, n_particles=4, iterations=1, workers=2, **TINY)
    assert (a.gains, a.cost, a.trace) == (b.gains, b.cost, b.trace)


def test_grid_search_tiny_budget_and_compare():
    sc = Scenario()
    g1 = grid_search_pid(sc, points_per_axis=2, seed=3, **TINY)
    g2 = grid_search_pid(sc, points_per_axis=2, seed=3, **TINY)
    assert g1.n_evaluations == 8 and math.isfinite(g1.cost)
    assert (g1.gains, g1.cost) == (g2.gains, g2.cost)
    corners = np.array(TINY["bounds"])
    assert all(v in row for v, row in zip(g1.gains.as_array(), corners))  # a grid point
    # a grid and a swarm on the same seed see the same noise: the PSO's J of the grid's
    # optimum is the grid's J (checked through compare, which runs both)
    out = compare_pso_grid(sc, seed=3, n_particles=3, iterations=1, points_per_axis=2, **TINY)
    assert out["grid"]["J"] == g1.cost
    assert out["pso"]["n_evaluations"] == 6 and out["grid"]["n_evaluations"] == 8
    assert math.isfinite(out["J_ratio_pso_over_grid"])


def test_diverging_candidates_cost_inf():
    """Kd = 0 with a large Ki is unstable on this plant (Routh: (d+Kd)(k+Kp) < m Ki):
    the run diverges and the candidate costs +inf, never NaN."""
    from graspsim.tuning.pid import PIDCost, _tuning_scenario

    sc = _tuning_scenario(Scenario(), (1.0, 1.0), 0, 1e-3)
    cost = PIDCost(sc)
    f = cost(np.array([[100.0, 8000.0, 0.0], [720.0, 3100.0, 8.0]]))
    assert f[0] == math.inf and math.isfinite(f[1])
    assert cost.n_diverged == 1


def test_tuning_lowers_j_against_the_papers_and_the_centre_gains_rerun_independently():
    """PSO's tuned gains, re-run here through the plain (uncompiled) closed loop on the same tuning
    noise, cost what the tuning reported and no more than the paper's gains (720, 3100, 8) or the
    box's centre; the trace's best never rises and ends at the reported J.

    The tuning evaluates candidates on the compiled loop, the re-run uses the Python loop of the
    same discrete closed loop: equal up to floating-point round-off (rel 1e-9). 6 x 5 runs at 1 ms
    halve the paper gains' J on this noise (seeds 3 and 7 tried: 0.52x and 0.46x), so the
    inequality has a wide margin, yet fails a search that returns a poor or random candidate."""
    from graspsim.controllers.feedback.pid import PID, PIDGains
    from graspsim.noise import draw_noise
    from graspsim.runner import run
    from graspsim.tuning.pid import DEFAULT_NOISE, _tuning_scenario, _tuning_seeds

    seed = 3
    res = tune_pid(Scenario(), seed=seed, n_particles=6, iterations=4, **TINY)
    noise_seed, _ = _tuning_seeds(seed)
    sc = _tuning_scenario(Scenario(), DEFAULT_NOISE, noise_seed, TINY["sample_period"])
    assert sc.noise.input_pct == 1.0 and sc.noise.output_pct == 1.0  # the tuning noise of Sec. IV-A
    noise = draw_noise(sc.noise, sc.n_samples, seed=sc.seed, tissue=sc.tissue)

    def J(gains) -> float:
        return run(PID(gains=PIDGains(*map(float, gains))), sc, backend="ode", fast=False, noise=noise).cost.total

    tuned = J(res.gains.as_array())
    assert tuned == pytest.approx(res.cost, rel=1e-9)
    paper, centre = J((720.0, 3100.0, 8.0)), J(np.mean(np.array(TINY["bounds"]), axis=1))
    assert math.isfinite(paper) and math.isfinite(centre)
    assert tuned <= paper and tuned <= centre, (tuned, paper, centre)
    best = [r.best_f for r in res.trace]
    assert all(a >= b for a, b in zip(best, best[1:]))  # the best never worsens
    assert best[-1] == res.cost and best[-1] < best[0]  # and the search did improve on its start
    assert res.trace[-1].best_x == tuple(res.gains.as_array())
