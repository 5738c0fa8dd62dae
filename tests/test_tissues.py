"""The tissue-model library (graspsim.tissues) against truths it did not write.

* the exponential model is the paper's plant bit for bit (tissue.py, integrator.py);
* numpy, CasADi and numba evaluate every model's rates alike on random states;
* Kelvin-Voigt: the damped-oscillator step response, and creep in the massless limit;
* QLV: stress relaxation after a ramp-and-hold against the Prony closed form, and the
  creep equilibrium of the plant under a held force;
* Hunt-Crossley: the restitution law of a free impact (Marhefka & Orin's exact relation
  and Hunt & Crossley's linear one);
* bad parameters raise ConfigError naming the field, the value and what is allowed.
"""

import math
from dataclasses import dataclass

import numpy as np
import pytest
from numba import njit
from numba.extending import register_jitable
from scipy.integrate import solve_ivp
from scipy.optimize import brentq

from graspsim import tissues
from graspsim.errors import ConfigError
from graspsim.integrator import rk4_step as paper_rk4_step
from graspsim.params import TissueParams
from graspsim.tissues import dynamics as D
from graspsim.tissues import exponential as paper
from graspsim.tissues.base import TissueModel, TissueRecord, check_number, set_field
from graspsim.tissues.qlv import QLVParams

JAW = {"mass": 2.0, "damping": 0.5}  # Sec. V, liver


def random_states(tissue, rng, n=200):
    """States across the working range: p in [-20, 80] mm, v in +-0.2 m/s, z in +-50 N."""
    nx = D.n_states(tissue)
    x = np.empty((n, nx))
    x[:, 0] = rng.uniform(-0.02, 0.08, n)
    x[:, 1] = rng.uniform(-0.2, 0.2, n)
    x[:, 2:] = rng.uniform(-50.0, 50.0, (n, nx - 2))
    return x, rng.uniform(-60.0, 60.0, n)


VARIANTS = [
    tissues.make("exponential"),
    tissues.make("exponential", alpha=60.0, beta=9.0),
    tissues.make("kelvin-voigt"),
    tissues.make("kelvin-voigt", k=1200.0, c=3.5),
    tissues.make("hunt-crossley"),
    tissues.make("hunt-crossley", k=900.0, n=2.2, lam=40.0),
    tissues.make("qlv"),
    tissues.make("qlv", alpha=12.0, beta=20.0, g=(0.1, 0.2, 0.4), tau=(0.05, 1.0, 30.0)),
]


# ----------------------------------------------------------------------------- registry


def test_registry_holds_the_four_models_with_their_state_counts():
    assert tissues.names() == ("exponential", "kelvin-voigt", "hunt-crossley", "qlv")
    assert tissues.DEFAULT == "exponential"
    assert [tissues.make(n).n_internal for n in tissues.names()] == [0, 0, 0, 2]
    assert tissues.make("qlv", g=(0.5,), tau=(2.0,)).n_internal == 1
    for name in tissues.names():
        rec = tissues.make(name)
        assert tissues.model_of(rec) is tissues.get(name)
        assert rec.to_dict()["model"] == name
        np.testing.assert_array_equal(
            rec.rest_state(0.01), np.r_[0.01, 0.0, np.zeros(rec.n_internal)]
        )


def test_exponential_defaults_are_the_papers_liver():
    assert TissueParams().law == tissues.make("exponential")
    assert tissues.make("exponential").packed().tolist() == [25.0, 15.0]


def test_documented_defaults_follow_from_their_sources():
    xmax = TissueParams().max_position  # ln(3)/15 m = 73.24 mm, Sec. V
    kv = tissues.make("kelvin-voigt")
    assert kv.k == paper.tissue_stiffness(0.0, 25.0, 15.0) and kv.c == 0.0  # Eq. 1 linearised at 0
    hc = tissues.make("hunt-crossley")
    assert hc.k * xmax**hc.n == pytest.approx(50.0, rel=1e-5)  # the peak force at x_max
    e = 1.0 - (2.0 / 3.0) * hc.lam / hc.k * xmax  # Hunt & Crossley at v_ref = 73.24 mm/s
    assert e == pytest.approx(0.9, abs=1e-5)
    q = tissues.make("qlv")
    assert (q.alpha, q.beta, q.g, q.tau, q.g_inf) == (25.0, 15.0, (0.3, 0.2), (0.5, 5.0), 0.5)
    assert float(q.relaxation(0.0)) == 1.0


@pytest.mark.parametrize(
    "name, params, field, allowed",
    [
        ("exponential", {"alpha": -1.0}, "tissue.exponential.alpha", "> 0"),
        ("exponential", {"beta": float("nan")}, "tissue.exponential.beta", "> 0"),
        ("exponential", {"alpha": None}, "tissue.exponential.alpha", "> 0"),  # missing
        ("kelvin-voigt", {"k": 0.0}, "tissue.kelvin-voigt.k", "> 0"),
        ("kelvin-voigt", {"c": -0.1}, "tissue.kelvin-voigt.c", ">= 0"),
        ("kelvin-voigt", {"c": float("inf")}, "tissue.kelvin-voigt.c", ">= 0"),
        ("hunt-crossley", {"n": 0.5}, "tissue.hunt-crossley.n", ">= 1"),
        ("hunt-crossley", {"lam": True}, "tissue.hunt-crossley.lam", ">= 0"),
        ("qlv", {"tau": (0.5, 0.0)}, "tissue.qlv.tau[1]", "> 0"),
        ("qlv", {"tau": (-1.0, 5.0)}, "tissue.qlv.tau[0]", "> 0"),
        ("qlv", {"g": (0.7, 0.4)}, "tissue.qlv.g", "sum to at most 1"),
        ("qlv", {"g": (0.3, -0.1)}, "tissue.qlv.g[1]", ">= 0"),
        ("qlv", {"g": (0.3,)}, "tissue.qlv.tau", "as many time constants as fractions"),
        ("qlv", {"g": ()}, "tissue.qlv.g", "non-empty list"),
        ("qlv", {"k": 3.0}, "tissue.qlv", "alpha, beta, g, tau"),  # not a qlv parameter
        ("kelvin-voigt", {"alpha": 25.0}, "tissue.kelvin-voigt", "k, c"),
    ],
)
def test_bad_parameters_are_refused_with_field_value_and_what_is_allowed(
    name, params, field, allowed
):
    with pytest.raises(ConfigError) as err:
        tissues.make(name, **params)
    assert err.value.field == field
    assert allowed in err.value.allowed and str(err.value).startswith(f"{field}: got ")


def test_unknown_model_is_refused_with_the_known_ones():
    with pytest.raises(ConfigError) as err:
        tissues.make("maxwell")
    assert err.value.field == "tissue" and err.value.value == "maxwell"
    assert "exponential, kelvin-voigt, hunt-crossley, qlv" in err.value.allowed


def test_state_of_the_wrong_size_is_refused():
    with pytest.raises(ConfigError, match="4 state rows for qlv"):
        D.dynamics(np.zeros(2), 0.0, tissues.make("qlv"), **JAW)


# ----------------------------------------------------------------------------- the paper's plant


@njit
def _paper_rk4_run(x0, forces, h, m, d, a, b):
    xs = np.empty((forces.shape[0] + 1, 2))
    x1, x2 = x0[0], x0[1]
    xs[0, 0], xs[0, 1] = x1, x2
    for k in range(forces.shape[0]):
        x1, x2 = paper_rk4_step(x1, x2, forces[k], h, m, d, a, b)
        xs[k + 1, 0], xs[k + 1, 1] = x1, x2
    return xs


def test_exponential_model_is_the_papers_plant_bit_for_bit():
    rng = np.random.default_rng(2)
    t = tissues.make("exponential")
    x, u = random_states(t, rng)
    np.testing.assert_array_equal(D.force(x.T, t), paper.tissue_force(x[:, 0], 25.0, 15.0))
    np.testing.assert_array_equal(
        D.dynamics(x.T, u, t, **JAW), paper.dynamics(x.T, u, TissueParams())
    )
    # the n-state numba RK4 against graspsim.integrator.rk4_step, both compiled: same bits
    forces = rng.uniform(-50.0, 50.0, 3000)
    ours = D.simulate(t, forces, h=1e-4, x0=[0.01, -0.02], **JAW)
    theirs = _paper_rk4_run(np.array([0.01, -0.02]), forces, 1e-4, 2.0, 0.5, 25.0, 15.0)
    np.testing.assert_array_equal(ours, theirs)
    # and both against the classical RK4 of Eq. 3 written out here in plain Python (an oracle
    # independent of the generated source): the same IEEE operations in the same order, so the
    # same bits (both call the C library's exp)
    np.testing.assert_array_equal(theirs[:301], _textbook_rk4(0.01, -0.02, forces[:300], 1e-4, 2.0, 0.5, 25.0, 15.0))


def _textbook_rk4(x1, x2, forces, h, m, d, a, b):
    def acc(p, v, u):
        return (u - d * v - a * (math.exp(b * p) - 1.0)) * (1.0 / m)

    out = [(x1, x2)]
    for u in forces:
        k1x, k1v = x2, acc(x1, x2, u)
        k2x = x2 + 0.5 * h * k1v
        k2v = acc(x1 + 0.5 * h * k1x, k2x, u)
        k3x = x2 + 0.5 * h * k2v
        k3v = acc(x1 + 0.5 * h * k2x, k3x, u)
        k4x = x2 + h * k3v
        k4v = acc(x1 + h * k3x, k4x, u)
        x1, x2 = (x1 + h / 6.0 * (k1x + 2.0 * k2x + 2.0 * k3x + k4x),
                  x2 + h / 6.0 * (k1v + 2.0 * k2v + 2.0 * k3v + k4v))
        out.append((x1, x2))
    return np.array(out)


def test_qlv_without_relaxation_is_the_exponential_exactly():
    # g = 0: F = 1.0 F_e + 0 z, the exponential law whatever the (finite) internal states
    forces = np.random.default_rng(3).uniform(-50.0, 50.0, 2000)
    q = tissues.make("qlv", g=(0.0, 0.0))
    xq = D.simulate(q, forces, h=1e-4, **JAW)
    xe = D.simulate(tissues.make("exponential"), forces, h=1e-4, **JAW)
    np.testing.assert_array_equal(xq[:, :2], xe)


# ----------------------------------------------------------------------------- three evaluations


@pytest.mark.parametrize("t", VARIANTS, ids=lambda t: f"{t.model}-{t.n_internal}")
def test_numpy_casadi_and_numba_rates_agree_on_random_states(t):
    # one source, three evaluators: they differ only in how exp and pow round (<= a few ulps)
    # of terms up to |F| ~ 1e3 N, so 1e-12 relative with a 1e-9 floor on m/s^2 and N/s
    rng = np.random.default_rng(4)
    x, u = random_states(t, rng)
    f = D.casadi_dynamics(t, **JAW)
    k = D.kernels(t)
    prm = t.packed()
    numpy_rates = D.dynamics(x.T, u, t, **JAW).T
    for i in range(x.shape[0]):
        cas = np.array(f(x[i], u[i])).ravel()
        nb = k.rates_njit(x[i].copy(), u[i], 2.0, 0.5, prm)
        np.testing.assert_allclose(cas, numpy_rates[i], rtol=1e-12, atol=1e-9)
        np.testing.assert_allclose(nb, numpy_rates[i], rtol=1e-12, atol=1e-9)
    fcas = D.casadi_force(t)
    np.testing.assert_allclose(
        [float(fcas(xi)) for xi in x], D.force(x.T, t), rtol=1e-12, atol=1e-9
    )


# ----------------------------------------------------------------------------- off the tissue


def test_behaviour_off_the_tissue():
    p = np.array([-0.05, -1e-3, -1e-12, 0.0])
    v = np.array([-0.3, 0.2, 1.0, -0.1])
    # Hunt-Crossley: no force at p <= 0, whatever the velocity
    hc = tissues.make("hunt-crossley")
    np.testing.assert_array_equal(D.force(np.stack([p, v]), hc), 0.0)
    # exponential and Kelvin-Voigt: the laws continued (bilateral), as the paper's Eq. 1
    np.testing.assert_array_equal(
        D.force(np.stack([p, v]), tissues.make("exponential")), 25.0 * (np.exp(15.0 * p) - 1.0)
    )
    np.testing.assert_array_equal(
        D.force(np.stack([p, v]), tissues.make("kelvin-voigt", c=2.0)), 375.0 * p + 2.0 * v
    )
    # QLV: held off the tissue (v = 0) every state relaxes with its own time constant
    q = tissues.make("qlv")
    x = np.array([-0.01, 0.0, 8.0, -4.0])
    np.testing.assert_array_equal(D.dynamics(x, 0.0, q, **JAW)[2:], [-8.0 / 0.5, 4.0 / 5.0])


# ----------------------------------------------------------------------------- Kelvin-Voigt


def _oscillator_step(t, *, m, c, k, F):
    """p(t) of m p'' + c p' + k p = F from rest: F/k (1 + (s2 e^{s1 t} - s1 e^{s2 t}) / (s1 - s2))."""
    disc = np.sqrt(complex(c * c - 4.0 * m * k))
    s1, s2 = (-c + disc) / (2.0 * m), (-c - disc) / (2.0 * m)
    return (F / k * (1.0 + (s2 * np.exp(s1 * t) - s1 * np.exp(s2 * t)) / (s1 - s2))).real


@pytest.mark.parametrize("c", [0.0, 3.0, 100.0], ids=["paper-damping", "underdamped", "overdamped"])
def test_kelvin_voigt_step_response_is_the_damped_oscillator(c):
    # m p'' + (d + c) p' + k p = F from rest. RK4's global error ~ T (h w)^4 w p_ss / 120
    # ~ 1e-13 m at h = 1e-4 s, w = 13.7 rad/s, T = 3 s: 1e-11 m is a 100x margin
    kv = tissues.make("kelvin-voigt", c=c)
    h, F, n = 1e-4, 30.0, 30000
    xs = D.simulate(kv, np.full(n, F), h=h, **JAW)
    t = h * np.arange(n + 1)
    truth = _oscillator_step(t, m=2.0, c=0.5 + c, k=375.0, F=F)
    np.testing.assert_allclose(xs[:, 0], truth, rtol=0, atol=1e-11)
    assert np.max(np.abs(truth)) > 0.05  # a real response (F/k = 80 mm scale), not zeros


def test_kelvin_voigt_creep_in_the_massless_limit():
    # c p' + k p = F from rest creeps as p = F/k (1 - exp(-k t / c)). With a jaw of mass m
    # the response departs from creep by O(m k / c^2) of F/k (singular perturbation), so
    # |p - creep| <= 2 F m / c^2, and halving m halves the departure.
    k, c, F = 375.0, 20.0, 30.0
    kv = tissues.make("kelvin-voigt", k=k, c=c)
    h, n = 2e-6, 100000  # h c / m <= 0.04 resolves the fast pole; T = 0.2 s = 3.75 c/k
    t = h * np.arange(n + 1)
    creep = F / k * (1.0 - np.exp(-k * t / c))
    errs = []
    for m in (1e-3, 5e-4):
        xs = D.simulate(kv, np.full(n, F), h=h, mass=m, damping=0.0)
        err = np.max(np.abs(xs[:, 0] - creep))
        assert err <= 2.0 * F * m / c**2
        errs.append(err)
    assert errs[0] / errs[1] == pytest.approx(2.0, rel=0.05)
    assert creep[-1] > 0.97 * F / k  # the run reaches the creep plateau


# ----------------------------------------------------------------------------- QLV


def _ramp_hold_closed_form(t, q: QLVParams, *, rate, t_ramp):
    """Force [N] of Fung's QLV after the ramp p = r t on [0, t_r], held at p0 = r t_r.

    Derivation. F(t) = g_inf F_e(p(t)) + sum_i g_i z_i(t) with
    z_i(t) = int_0^t exp(-(t - s)/tau_i) dF_e/ds ds (the hereditary integral of G(t) =
    g_inf + sum g_i exp(-t/tau_i) against dF_e, split term by term). During the ramp
    dF_e/ds = alpha beta r exp(beta r s), so

        z_i(t) = alpha beta r exp(-t/tau_i) int_0^t exp((beta r + 1/tau_i) s) ds
               = alpha beta r (exp(beta r t) - exp(-t/tau_i)) / (beta r + 1/tau_i),

    and in the hold dF_e/ds = 0, so z_i(t) = z_i(t_r) exp(-(t - t_r)/tau_i) and
    F(t) = g_inf F_e(p0) + sum_i g_i z_i(t_r) exp(-(t - t_r)/tau_i): the Prony series.
    As t_r -> 0, z_i(t_r) -> F_e(p0) and F -> F_e(p0) G(t - t_r), the step relaxation.
    """
    a, b, r = q.alpha, q.beta, rate
    tc = np.minimum(t, t_ramp)
    f = q.g_inf * a * (np.exp(b * r * tc) - 1.0)
    for gi, ti in zip(q.g, q.tau):
        z = a * b * r * (np.exp(b * r * tc) - np.exp(-tc / ti)) / (b * r + 1.0 / ti)
        f = f + gi * z * np.exp(-np.maximum(t - t_ramp, 0.0) / ti)
    return f


@pytest.mark.parametrize("t_ramp", [1.0, 0.05])
def test_qlv_stress_relaxation_after_ramp_and_hold_is_the_prony_closed_form(t_ramp):
    # the model's own force and internal_rate, driven by the prescribed ramp-and-hold and
    # integrated by scipy's DOP853 (rtol 1e-12, atol 1e-10 N): the force agrees to 1e-7 N
    q = tissues.make("qlv")
    model, prm = tissues.get("qlv"), q.packed()
    p0 = math.log(2.0) / 15.0  # 46.21 mm, the paper's hold (Sec. II-B)
    r = p0 / t_ramp

    def kin(t):
        return (r * t, r) if t <= t_ramp else (p0, 0.0)

    def rhs(t, z):
        p, v = kin(t)
        return [model.internal_rate(i, p, v, z, prm) for i in range(q.n_internal)]

    ramp = solve_ivp(
        rhs, (0.0, t_ramp), [0.0, 0.0], method="DOP853", rtol=1e-12, atol=1e-10, dense_output=True
    )
    hold = solve_ivp(
        rhs,
        (t_ramp, t_ramp + 60.0),
        ramp.y[:, -1],
        method="DOP853",
        rtol=1e-12,
        atol=1e-10,
        dense_output=True,
    )
    t = np.concatenate([np.linspace(0.0, t_ramp, 50), t_ramp + np.linspace(0.0, 60.0, 400)[1:]])
    z = np.concatenate([ramp.sol(t[t <= t_ramp]), hold.sol(t[t > t_ramp])], axis=1)
    p = np.where(t <= t_ramp, r * t, p0)
    force = model.force(p, 0.0 * t, z, prm)
    truth = _ramp_hold_closed_form(t, q, rate=r, t_ramp=t_ramp)
    np.testing.assert_allclose(force, truth, rtol=0, atol=1e-7)
    # and the numbers tell a relaxation: from the peak at t_r towards g_inf F_e(p0) = 12.5 N
    assert truth[0] == 0.0 and force[-1] == pytest.approx(12.5, abs=1e-3)
    assert np.max(force) > 15.0


def test_qlv_plant_creeps_to_the_relaxed_equilibrium_under_a_held_force():
    # a held force u creeps to g_inf F_e(p) = u: p = ln(1 + u / (g_inf alpha)) / beta (44.9 mm
    # at 12 N), not the exponential's ln(1 + u/alpha)/beta (26.1 mm). Creep is slower than
    # relaxation: the retardation times, the zeros of g_inf + sum g_i s tau_i / (1 + s tau_i),
    # are 0.70 s and 7.10 s. After 150 s the slow one leaves e^-21 ~ 1e-9 of the 19-mm creep:
    # 1e-8 m is the stated bound (RK4's own error at 1 ms is far below it).
    q = tissues.make("qlv")
    u = 12.0
    xs = D.simulate(q, np.full(15000, u), h=1e-3, substeps=10, **JAW)  # 150 s at 1 ms
    p_relaxed = math.log1p(u / (q.g_inf * q.alpha)) / q.beta
    assert xs[-1, 0] == pytest.approx(p_relaxed, abs=1e-8)
    assert paper.steady_position(u, 25.0, 15.0) < 0.6 * p_relaxed
    # and the internal states end at rest: dF_e/dt = 0, so z = 0
    np.testing.assert_allclose(xs[-1, 2:], 0.0, atol=1e-6)


# ----------------------------------------------------------------------------- Hunt-Crossley


def _exact_rebound(a, v_in):
    """v_out < 0 of a (v_out - v_in) = ln((1 + a v_out)/(1 + a v_in)) (Marhefka & Orin 1999)."""

    def f(w):
        return a * (w - v_in) - math.log((1.0 + a * w) / (1.0 + a * v_in))

    return brentq(f, -1.0 / a * (1.0 - 1e-15), 0.0, xtol=1e-16, rtol=1e-15)


@pytest.mark.parametrize("n, mass", [(1.5, 2.0), (1.0, 0.5), (2.2, 2.0)])
@pytest.mark.parametrize("a", [0.2, 1.0, 3.0, 8.0])
def test_hunt_crossley_impact_obeys_the_restitution_law(n, mass, a):
    # A free mass at v_in = 0.1 m/s into the tissue, no actuator and no other damping. After
    # release (x < 0) the force is zero and v is constant, so v at the end is v_out. RK4 at
    # h = 2e-5 s; the one step that straddles release sees the kink of x^n at x = 0. Measured
    # errors: <= 5e-13 m/s for n = 1.5, 1e-15 for n = 2.2, but up to 7e-9 for n = 1 (the
    # force's slope jumps at release: RK4 is locally low-order in that step). Bounds: 1e-11 m/s
    # for n > 1, 2e-8 m/s for n = 1; across these lambda the law moves v_out by ~0.04 m/s.
    k, v_in = 2522.55, 0.1
    hc = tissues.make("hunt-crossley", k=k, n=n, lam=a * k)
    xs = D.simulate(hc, np.zeros(1500), h=2e-5, substeps=50, mass=mass, damping=0.0, x0=[0.0, v_in])
    assert xs[-1, 0] < 0.0 and xs[:, 0].max() > 1e-4  # it went in, and came out
    v_out = xs[-1, 1]
    assert v_out == pytest.approx(_exact_rebound(a, v_in), abs=1e-11 if n > 1 else 2e-8)
    e = -v_out / v_in
    # energy lost in the impact, m v_in^2 (1 - e^2) / 2, grows with lambda
    assert 0.0 < 0.5 * mass * v_in**2 * (1.0 - e * e) < 0.5 * mass * v_in**2


def test_hunt_crossleys_linear_relation_is_the_small_damping_limit():
    # e = 1 - (2/3) a v_in (Hunt & Crossley 1975) is the exact law's first order in a v_in:
    # the remainder is O((a v_in)^2) (from the next terms of the log series)
    v_in = 0.1
    for a in (0.05, 0.1, 0.2, 0.5):
        e = -_exact_rebound(a, v_in) / v_in
        linear = 1.0 - (2.0 / 3.0) * a * v_in
        assert abs(e - linear) <= (a * v_in) ** 2
        assert abs(e - 1.0) > 10 * abs(e - linear)  # the linear term is what is being checked


# ----------------------------------------------------------------------------- extension


@dataclass(frozen=True)
class _MaxwellParams(TissueRecord):
    """A toy: a spring k in parallel with a Maxwell arm (spring k1, damper c1), one state."""

    model = "toy-sls"
    k: float = 300.0
    """k: parallel spring in [N/m]."""
    k1: float = 200.0
    """k1: Maxwell spring in [N/m]."""
    c1: float = 50.0
    """c1: Maxwell damper in [N s/m]."""

    def __post_init__(self):
        for name in ("k", "k1", "c1"):
            set_field(
                self, name, check_number("toy-sls", name, getattr(self, name), low=0.0, strict=True)
            )

    @property
    def n_internal(self):
        return 1

    def packed(self):
        return np.array([self.k, self.k1, self.c1])


@register_jitable
def _sls_force(p, v, z, prm):
    return prm[0] * p + prm[1] * (p - z[0])


@register_jitable
def _sls_rate(i, p, v, z, prm):
    return prm[1] * (p - z[0]) / prm[2]  # the damper's elongation z: c1 z' = k1 (p - z)


def test_a_new_model_is_one_module_and_a_registration():
    toy = TissueModel("toy-sls", _MaxwellParams, _sls_force, _sls_rate, "standard linear solid")
    tissues.register(toy)
    try:
        with pytest.raises(ConfigError):
            tissues.register(toy)
        t = tissues.make("toy-sls", k1=400.0)
        x = np.array([0.02, 0.1, 0.005])
        want = [0.1, (10.0 - 0.5 * 0.1 - (300 * 0.02 + 400 * 0.015)) / 2.0, 400 * 0.015 / 50.0]
        np.testing.assert_allclose(D.dynamics(x, 10.0, t, **JAW), want, rtol=1e-14)
        np.testing.assert_allclose(
            np.array(D.casadi_dynamics(t, **JAW)(x, 10.0)).ravel(), want, rtol=1e-14
        )
        # under a held force the solid creeps to u / k (the Maxwell arm relaxes)
        xs = D.simulate(t, np.full(4000, 15.0), h=1e-3, substeps=5, **JAW)
        assert xs[-1, 0] == pytest.approx(15.0 / 300.0, rel=1e-6)
    finally:
        tissues.MODELS.pop("toy-sls", None)
    assert "toy-sls" not in tissues.names()
