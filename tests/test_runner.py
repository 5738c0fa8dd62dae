"""The closed-loop runner: fast path = plain path, exact tracking, conventions, errors."""

import numpy as np
import pytest

from graspsim.controllers import available, make
from graspsim.controllers.core import laws
from graspsim.controllers.core.base import CompiledLaw, Controller
from graspsim.controllers.core.lawparams import TableParams
from graspsim.errors import SimulationDiverged
from graspsim.presets import Conventions, Scenario
from graspsim.runner import run

CONTROLLERS = ("feedforward", "fldb", "fldb-adaptive", "mpc", "mpc-adaptive", "mpc-robust", "mpc-robust-adaptive",
               "mpc_fast", "mpc_rti", "olopt", "pid")


def test_every_controller_is_checked_fast_against_plain():
    # policy needs a policy file: its compiled = plain check is tests/test_policy.py's
    assert tuple(sorted(CONTROLLERS + ("policy",))) == available()


@pytest.mark.parametrize("backend", ["ode", "mujoco"])
@pytest.mark.parametrize("name", CONTROLLERS)
def test_compiled_loop_equals_plain_loop(name, backend, short):
    """The same law functions and plant step, compiled or in Python, on a 2-s grasp at 0.1 ms.

    Table laws (feedforward, olopt) apply the same forces, bit for bit; on MuJoCo both paths
    call the same mj_step, so the states are equal too. Elsewhere the paths may differ at
    round-off: numba contracts a*b + c into an FMA and has its own exp (the ODE's RK4, the
    pid, fldb and EKF laws); the loops are stable, so the difference stays within 1e-12 of
    the signal's scale (measured <= 3e-10 relative per element, <= 3e-16 of max|x|). MPC
    re-plans from inputs that differ at that round-off, and its solver answers agree to
    the same bound (measured 8e-15 of max|x|, 3e-14 N in u). mpc_rti re-plans every 1 ms, so
    2000 QPs (HPIPM's interior point, 3 iterations each) propagate that round-off in 2 s:
    measured 2.3e-12 of max|x|, so its bound is 1e-10 of the scale (1e-11 m here), far below any
    physical effect and still a test that a different law on either path would fail.
    """
    # mpc-robust's first plan is IPOPT's (tol 1e-10 on the scaled problem), its warm re-plans Newton
    # SQP's (step <= 1e-5); inputs that differ at round-off can take either another iteration, so its
    # plans agree to that tolerance, not to round-off: its bound is 1e-10 (measured 1.7e-15 of
    # max|x| at 5 %/5 % on both backends; with IPOPT at every re-plan the two paths parted by 0.4 m
    # at 5 %/5 %, an ill-conditioned stacked NLP, and were compared at 1 %/1 %).
    rel = 1e-10 if name in ("mpc_rti", "mpc-robust", "mpc-robust-adaptive") else 1e-12
    sc = short.with_noise(5.0, 5.0, seed=11)
    fast = run(make(name), sc, backend=backend, fast=True)
    plain = run(make(name), sc, backend=backend, fast=False)
    assert (fast.path, plain.path) == ("fast", "plain") and fast.backend == plain.backend == backend
    if name in ("feedforward", "olopt"):
        np.testing.assert_array_equal(fast.u_applied, plain.u_applied)
    if name in ("feedforward", "olopt") and backend == "mujoco":
        np.testing.assert_array_equal(fast.x, plain.x)
        assert fast.cost == plain.cost
    else:
        assert np.max(np.abs(fast.x - plain.x)) <= rel * np.max(np.abs(fast.x))
        assert np.max(np.abs(fast.u_cmd - plain.u_cmd)) <= rel * np.max(np.abs(fast.u_cmd))
        assert fast.cost.total == pytest.approx(plain.cost.total, rel=rel)


@pytest.mark.parametrize("backend", ["ode", "mujoco"])
def test_feedforward_tracks_the_reference_exactly_without_noise(backend, paper):
    # Eq. 1 along the reference, held at each period's midpoint: the tracking error is the
    # O(dt^2) error of the held force (~3e-10 m here), so the state part of J is ~1e-16,
    # round-off compared with the control part (5e-7) and with every controller's J.
    r = run(make("feedforward"), paper, backend=backend)
    assert np.max(np.abs(r.x[:, 0] - r.x_ref[:, 0])) < 1e-9
    assert r.cost.position + r.cost.velocity < 1e-14
    assert r.cost.control > 1e-7


def test_feedforward_error_is_second_order_in_the_period(short):
    # halving dt divides the held-force error, and so the tracking error, by 4 (+-20 %)
    errs = []
    for dt in (4e-4, 2e-4):
        sc = Scenario(reference_spec=short.reference_spec, conventions=Conventions(sample_period=dt))
        r = run(make("feedforward"), sc)
        errs.append(np.max(np.abs(r.x[:, 0] - r.x_ref[:, 0])))
    assert errs[0] / errs[1] == pytest.approx(4.0, rel=0.2)


def test_measured_cost_adds_the_output_noise_power(paper):
    # Open loop ignores the measurement, so J_measured - J_true is sum (n^2 + 2 e n) dt
    # = (0.05 x 73.24 mm)^2 x 20 s = 2.68e-4 (the paper's OLOPT output-noise figure) up
    # to the sample's relative std sqrt(2/N) = 0.3 %; 1.5 % allows five of them.
    r = run(make("feedforward"), paper.with_noise(0.0, 5.0, seed=5))
    expected = (0.05 * paper.tissue.max_position) ** 2 * 20.0
    assert r.costs["measured"].total - r.costs["true"].total == pytest.approx(expected, rel=0.015)
    assert r.cost is r.costs["measured"]


def test_applied_control_convention_counts_the_input_noise(paper):
    # Applied force = command + noise: the control term gains rho * (2.5 N)^2 * 20 s
    sc = paper.with_noise(5.0, 0.0, seed=6)
    applied = run(make("feedforward"), sc)
    commanded = run(
        make("feedforward"), Scenario(conventions=Conventions(cost_control="commanded"), noise=sc.noise, seed=6)
    )
    rho = paper.weights.rho(paper.tissue)
    extra = applied.cost.control - commanded.cost.control
    assert extra == pytest.approx(rho * 2.5**2 * 20.0, rel=0.015)


def test_same_seed_same_numbers(short):
    sc = short.with_noise(3.0, 3.0, seed=9)
    a = run(make("feedforward"), sc)
    b = run(make("feedforward"), sc)
    assert a.cost == b.cost and np.array_equal(a.x, b.x)


class _Runaway(Controller):
    has_compiled = True

    def reset(self, scenario):
        self.table = np.full((scenario.n_samples, 1), -5000.0)

    def act(self, k, t, y):
        return -5000.0

    def compiled(self, k, t, y):
        return CompiledLaw(laws.TABLE, TableParams(), np.zeros(1), self.table, self.table.shape[0])


@pytest.mark.parametrize("fast", [True, False])
def test_blow_up_stops_with_time_and_state(fast, short):
    # pulling the jaw out of the tissue (which can resist with at most alpha = 25 N) runs away
    sc = Scenario(tissue=type(short.tissue)(peak_force=1e4), reference_spec=short.reference_spec)
    with pytest.raises(SimulationDiverged) as err:
        run(_Runaway(), sc, fast=fast)
    assert err.value.time > 0 and abs(err.value.state[0]) > 1.0
    assert "t=" in str(err.value) and "x1=" in str(err.value)


def test_rollout_records_what_was_applied(short):
    r = run(make("feedforward"), short.with_noise(5.0, 5.0, seed=1))
    n = short.n_samples
    assert r.x.shape == (n + 1, 2) and r.y.shape == (n, 2) and r.u_cmd.shape == (n,)
    np.testing.assert_allclose(r.u_applied, np.clip(r.u_cmd + r.noise.input, -50, 50), rtol=0, atol=0)
    np.testing.assert_array_equal(r.y[:, 0], r.x[:-1, 0] + r.noise.position)
    assert r.config["scenario"]["conventions"]["sample_period"] == 1e-4


def test_noise_of_the_wrong_length_is_refused(short):
    from graspsim.errors import ConfigError
    from graspsim.noise import NoiseSpec, draw_noise

    bad = draw_noise(NoiseSpec(1.0, 1.0), short.n_samples - 1, seed=0, tissue=short.tissue)
    with pytest.raises(ConfigError, match="noise"):
        run(make("feedforward"), short, noise=bad)


class _UnknownLaw(_Runaway):
    """A controller whose compiled law names a kind no law has."""

    name = "unknown-law"

    def compiled(self, k, t, y):
        return CompiledLaw(99, TableParams(), np.zeros(1), self.table, self.table.shape[0])


def test_unknown_law_kind_raises_on_both_paths(short):
    # the dispatch itself, called as plain Python and compiled into the loop: an error listing the
    # known kinds, never a NaN force (the runner names the offending kind, below)
    row = np.zeros(1)
    with pytest.raises(ValueError, match=r"unknown law kind; allowed: 0 \(TABLE\)"):
        laws.evaluate(99, np.zeros(1), np.zeros(1), row, 0.0, 0.0)
    from graspsim.fastloop import OTHER_KIND, segment_for
    from graspsim.plants import make_plant

    # the compiled loop holds one law: an unknown kind has no loop, and a loop refuses another's kind
    with pytest.raises(ValueError, match=r"unknown law kind; allowed: 0 \(TABLE\).*\(got 99\)"):
        segment_for("ode", law=99)
    plant = make_plant("ode", short)
    plant.reset((0.0, 0.0))
    _, plant_tuple, x = plant.compiled_step()
    n = 3
    z = np.zeros(n)
    with pytest.raises(ValueError, match=OTHER_KIND):
        segment_for("ode", law=laws.TABLE)(99, np.zeros(1), np.zeros(1), np.zeros((n, 1)), 0, n, x, z, z, z, True,
                                           1.0, plant_tuple, np.zeros((n + 1, 2)), np.zeros((n, 2)), np.zeros(n),
                                           np.zeros(n))
    # the runner refuses it before the loop starts, naming the controller and the kind
    with pytest.raises(ValueError, match=r"controller 'unknown-law' .*law kind 99 at sample 0"):
        run(_UnknownLaw(), short, fast=True)


def test_one_loop_body_plain_and_compiled():
    """graspsim.loopbody is the measurement and the checks of both loops: the same values called
    from Python and compiled (exact: one addition each), and NaN velocity without velocity sensing."""
    from numba import njit

    from graspsim.loopbody import command_diverged, measure, state_diverged

    @njit
    def compiled(x, pn, vn, mv, u, runaway):
        y1, y2 = measure(x[0], x[1], pn, vn, mv)
        return y1, y2, command_diverged(u), state_diverged(x, runaway)

    x = np.array([0.01, -0.2, 3.0, 4.0])
    for mv in (True, False):
        plain = (*measure(x[0], x[1], 1e-3, 2e-3, mv), command_diverged(1.0), state_diverged(x, 1.0))
        comp = compiled(x, 1e-3, 2e-3, mv, 1.0, 1.0)
        assert plain[0] == comp[0] == 0.01 + 1e-3 and plain[2:] == comp[2:] == (False, False)
        assert (np.isnan(plain[1]) and np.isnan(comp[1])) if not mv else plain[1] == comp[1] == -0.2 + 2e-3
    bad = x.copy()
    bad[3] = np.nan  # an internal tissue state counts too
    assert state_diverged(bad, 1.0) and compiled(bad, 0.0, 0.0, True, np.inf, 1.0)[2:] == (True, True)
    assert state_diverged(np.array([1.5, 0.0]), 1.0) and not state_diverged(np.array([0.5, 0.0]), 1.0)
