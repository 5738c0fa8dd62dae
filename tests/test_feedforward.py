"""The feedforward of Eq. 1 for any believed tissue model: z_r along the reference, u_ff, tracking."""

import numpy as np
import pytest
from conftest import SHORT_REFERENCE
from scipy.integrate import quad

from graspsim import tissues
from graspsim.controllers import make
from graspsim.controllers.feedback.feedforward import feedforward, feedforward_force, reference_states
from graspsim.params import TissueParams
from graspsim.presets import Conventions, Scenario
from graspsim.runner import run

RECORDS = {
    "exponential": tissues.make("exponential"),
    "kelvin-voigt": tissues.make("kelvin-voigt", k=400.0, c=2.0),
    "hunt-crossley": tissues.make("hunt-crossley"),
    "qlv": tissues.make("qlv"),
}


def _scenario(record, **kw):
    return Scenario(plant_tissue=record, model_tissue=record, **kw)


def test_exponential_record_is_the_paper_feedforward_bit_for_bit():
    sc = Scenario(model=TissueParams(alpha=30.0, beta=12.0))
    t = np.linspace(0.0, 20.0, 4001)
    ref = sc.belief_reference
    np.testing.assert_array_equal(feedforward_force(ref, t, sc.belief_record), feedforward_force(ref, t))
    assert feedforward(ref, t, sc.belief_record).z.shape == (4001, 0)


def test_qlv_reference_states_are_funs_convolution_integral():
    # An independent truth: z_i(t) = integral_0^t exp(-(t-s)/tau_i) d/ds F_e(x1r(s)) ds (Fung's
    # QLV, graspsim/tissues/qlv.py) by adaptive quadrature (epsabs 1e-12 N), against the RK4 of
    # the internal rate: RK4 at 1 ms is O(h^4), ~1e-11 N here; the bound 1e-8 N of |z| ~ 20 N
    # leaves the quadrature room and fails on any wrong rate, step or start.
    rec = tissues.make("qlv", g=(0.3, 0.2), tau=(0.5, 5.0))
    ref = Scenario(model_tissue=rec).belief_reference
    t = np.array([0.15, 0.7, 1.0, 1.23456, 4.0, 9.5, 10.0, 14.2])
    z = reference_states(ref, t, rec)
    kinks = [0.0, 0.3, 0.7, 1.0, 9.0, 9.3, 9.7, 10.0]

    def dfe(s):
        p, v, _ = ref.evaluate(np.array(s))
        return float(rec.alpha * rec.beta * np.exp(rec.beta * p) * v)

    for k, tk in enumerate(t):
        for i, tau in enumerate(rec.tau):
            exact, _ = quad(lambda s: np.exp(-(tk - s) / tau) * dfe(s), 0.0, tk,
                            points=[p for p in kinks if p < tk], epsabs=1e-12, epsrel=1e-13, limit=200)
            assert z[k, i] == pytest.approx(exact, abs=1e-8)
    assert np.max(np.abs(z)) > 5.0  # the test saw the memory, not zeros


def test_reference_states_converge_at_rk4_order():
    # halving the step divides RK4's error by ~16; the 1 ms default is within 1e-10 N of 0.25 ms
    rec = RECORDS["qlv"]
    ref = Scenario(model_tissue=rec).belief_reference
    t = np.linspace(0.0, 20.0, 97)
    z1, z2, z4 = (reference_states(ref, t, rec, step=h) for h in (2e-3, 1e-3, 5e-4))
    e1, e2 = np.max(np.abs(z1 - z4)), np.max(np.abs(z2 - z4))
    assert e2 < 1e-10 and e1 / e2 > 10.0


def test_feedforward_at_arbitrary_times_is_the_model_force_on_z_r():
    rec = RECORDS["qlv"]
    sc = Scenario(model_tissue=rec, model=TissueParams(mass=2.5, damping=0.7))
    ref = sc.belief_reference
    t = np.array([[0.0, 0.33], [1.7, 9.123]])
    out = feedforward(ref, t, rec)
    p, v, a = ref.evaluate(t)
    z = reference_states(ref, t, rec)
    fe = rec.alpha * (np.exp(rec.beta * p) - 1.0)
    expected = 2.5 * a + 0.7 * v + rec.g_inf * fe + rec.g[0] * z[..., 0] + rec.g[1] * z[..., 1]
    np.testing.assert_allclose(out.u, expected, rtol=1e-13, atol=1e-12)
    assert out.z.shape == (2, 2, 2) and out.u.shape == (2, 2)
    assert np.all(out.z[0, 0] == 0.0)  # at rest at t = 0


@pytest.mark.parametrize("name", list(RECORDS))
def test_feedforward_tracks_the_reference_on_a_plant_equal_to_the_belief(name):
    # Eq. 1 with the model's force along the reference, held at the period's midpoint, on a plant
    # equal to the belief: the tracking error is the O(dt^2) error of the held force (the
    # exponential's is 3e-10 m on the paper's 20 s, 2.6e-9 m on this 2-s grasp with its 0.1-s
    # corners), so < 1e-8 m at 0.1 ms (measured 2.6e-9 to 3.0e-9 m), and halving dt divides it by
    # 4 (+-20 %). Hunt-Crossley's x^1.5 has an unbounded second derivative at first contact, so
    # its constant is 9x (2.3e-8 m measured; bound 5e-8 m), still second order (ratio 3.97).
    # A feedforward missing z_r misses by ~mm on qlv (below).
    errs = []
    for dt in (2e-4, 1e-4):
        sc = _scenario(RECORDS[name], reference_spec=SHORT_REFERENCE, conventions=Conventions(sample_period=dt))
        r = run(make("feedforward"), sc)
        errs.append(np.max(np.abs(r.x[:, 0] - r.x_ref[:, 0])))
    assert errs[1] < (5e-8 if name == "hunt-crossley" else 1e-8)
    assert errs[0] / errs[1] == pytest.approx(4.0, rel=0.2)


def test_a_feedforward_without_the_tissue_memory_does_not_track_qlv():
    sc = Scenario(plant_tissue=RECORDS["qlv"], reference_spec=SHORT_REFERENCE)  # belief: exponential
    r = run(make("feedforward"), sc)
    assert np.max(np.abs(r.x[:, 0] - r.x_ref[:, 0])) > 1e-3


def test_cached_tables_are_read_only_and_survive_a_learner_writing_its_copy():
    """The process's feedforward and terminal tables (shared by every run on one task) are
    read-only; ``mpc-adaptive``, which rewrites its feedforward at each re-plan, writes its own
    copy, so after its run the cached tables still equal Eq. 1 and x_r recomputed from scratch
    (tolerance 0: the same arithmetic on the same times)."""
    from graspsim.controllers.feedback.feedforward import feedforward_table, sample_times
    from graspsim.controllers.mpc.nominal import terminal_table

    sc = Scenario(reference_spec=SHORT_REFERENCE, conventions=Conventions(sample_period=1e-3),
                  tissue=TissueParams(alpha=40.0, beta=12.0), model=TissueParams()).with_noise(5.0, 5.0, seed=1)
    ref, n, dt = sc.belief_reference, sc.n_samples, sc.conventions.sample_period
    run(make("mpc-adaptive", applied_horizon=0.1), sc)
    u = feedforward_table(ref, n, dt, sc.model_tissue)
    x = terminal_table(ref, n, dt, 1.0)
    assert not u.flags.writeable and not x.flags.writeable
    with pytest.raises(ValueError):
        u[0] = 1.0
    np.testing.assert_array_equal(u, feedforward_force(ref, sample_times(n, dt), sc.model_tissue))
    x1r, x2r, _ = ref.evaluate(np.arange(n) * dt + 1.0)
    np.testing.assert_array_equal(x, np.stack([x1r, x2r], axis=1))


def test_mpc_reference_table_is_shared_read_only_and_equal_to_a_fresh_one():
    """MPC's reference at every collocation point of the run is computed once per process for a
    belief and task: a second run reads the very same read-only arrays, equal to the table computed
    from scratch (tolerance 0), and their two runs give the same J."""
    sc = Scenario(reference_spec=SHORT_REFERENCE, conventions=Conventions(sample_period=1e-3)).with_noise(
        5.0, 5.0, seed=2)
    a, b = make("mpc", applied_horizon=0.1), make("mpc", applied_horizon=0.1)
    ra, rb = run(a, sc), run(b, sc)
    assert a._ref_tables[0] is b._ref_tables[0] and ra.cost.total == rb.cost.total
    table = a._problem.shared_reference_table(sc.belief_reference, a._n_mesh)
    fresh = a._problem.reference_table(sc.belief_reference, a._n_mesh)
    for cached, new in zip(table, fresh):
        assert not cached.flags.writeable
        np.testing.assert_array_equal(cached, new)
