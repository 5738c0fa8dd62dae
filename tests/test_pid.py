"""PID (Sec. IV-A): configuration, linearised poles, decay rate, plain = compiled, ODE = MuJoCo."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from graspsim.controllers.core import laws
from graspsim.controllers.core.base import make
from graspsim.controllers.feedback.pid import PID, PIDGains, PIDOptions
from graspsim.errors import ConfigError
from graspsim.presets import Conventions, Scenario
from graspsim.reference import ReferenceSpec
from graspsim.runner import run
from graspsim.tissues.exponential import linearization

EPS = np.finfo(float).eps


def test_paper_gains_are_the_default():
    assert PIDGains() == PIDGains(720.0, 3100.0, 8.0)
    c = make("pid")
    assert (c.gains.kp, c.gains.ki, c.gains.kd) == (720.0, 3100.0, 8.0)
    # the textbook derivative: differenced position, filtered at Td / N with N = 10
    assert c.options.derivative == "difference"
    assert c.filter_time_constant == pytest.approx(8.0 / (10 * 720.0), rel=1e-15)


@pytest.mark.parametrize(
    "kwargs, field",
    [
        ({"kp": -1.0}, "pid.kp"),
        ({"derivative": "forward"}, "pid.derivative"),
        ({"derivative_filter": -1e-3}, "pid.derivative_filter"),
        ({"anti_windup": 1}, "pid.anti_windup"),
    ],
)
def test_bad_options_name_their_field(kwargs, field):
    with pytest.raises(ConfigError) as exc:
        PID(**kwargs)
    assert exc.value.field == field


def test_position_only_measurement_needs_difference_derivative():
    sc = Scenario(conventions=Conventions(sample_period=1e-3, measurement="position"))
    with pytest.raises(ConfigError) as exc:
        run(PID(derivative="velocity"), sc)
    assert exc.value.field == "pid.derivative"
    # the backward difference works there, and without noise tracks like the velocity form:
    # (y_k - y_{k-1})/dt is the velocity half a period earlier, an O(dt) change of J.
    j_diff = run(PID(derivative="difference", derivative_filter=0.0), sc).cost.total
    j_vel = run(
        PID(derivative="velocity", derivative_filter=0.0), replace(sc, conventions=Conventions(sample_period=1e-3))
    ).cost.total
    assert abs(j_diff - j_vel) / j_vel < 0.05


def test_conditional_integration_holds_the_integral_in_saturation():
    """A huge error saturates u: with anti-windup the integral stays, without it grows by e dt."""
    row = np.array([0.05, 0.0])
    for aw, expected in ((1.0, 0.0), (0.0, 0.05 * 1e-4)):
        params = np.array([720.0, 3100.0, 8.0, 1e-4, 0.0, 0.0, aw, 50.0])
        state = np.zeros(4)
        u = laws.pid_law(params, state, row, 0.0, 0.0)
        assert u == pytest.approx(720.0 * 0.05)  # 36 N, below the limit: integrates either way
        state[:] = 0.0
        params[0] = 2000.0  # 100 N: saturated, and e > 0 pushes further out
        laws.pid_law(params, state, row, 0.0, 0.0)
        assert state[0] == expected


def _closed_loop_matrix(p0, tissue, kp, ki, kd):
    """Plant linearised at (p0, 0) with continuous PID; state (dx1, dx2, int e), e = -dx1."""
    A, B = linearization(p0, tissue)
    K = np.array([[kp, kd]])
    top = np.hstack([A - B @ K, B * ki])
    bottom = np.array([[-1.0, 0.0, 0.0]])
    return np.vstack([top, bottom])


@pytest.mark.parametrize("fraction", [0.5, 1e-3])
@pytest.mark.parametrize("gains", [(720.0, 3100.0, 8.0), (1500.0, 500.0, 30.0)])
def test_linearised_poles_are_the_roots_of_the_characteristic_polynomial(fraction, gains):
    """eig of the linearised loop = roots of m s^3 + (d + Kd) s^2 + (k + Kp) s + Ki.

    Two computations (matrix eigenvalues vs polynomial roots), both backward stable:
    agreement to 1e-9 relative to the largest pole.
    """
    kp, ki, kd = gains
    sc = Scenario(reference_spec=ReferenceSpec(hold_force_fraction=fraction))
    tis = sc.tissue
    p0 = sc.reference.hold_position
    k = tis.alpha * tis.beta * np.exp(tis.beta * p0)
    poly = [tis.mass, tis.damping + kd, k + kp, ki]
    eig = np.sort_complex(np.linalg.eigvals(_closed_loop_matrix(p0, tis, kp, ki, kd)))
    roots = np.sort_complex(np.roots(poly))
    assert np.max(np.abs(eig - roots)) < 1e-9 * np.max(np.abs(roots))
    assert np.all(roots.real < 0)


def test_small_step_decays_at_the_dominant_pole():
    """A tiny step (0.13 mm, linear to 0.2 % in stiffness) decays at the dominant complex pole.

    The rate and frequency are estimated from the simulated error by a least-squares
    AR(2) fit (Prony) of e(t) sampled every 5 ms on [5, 13.9] s, where the fast real
    pole (-2.85/s vs -0.70/s) has died out by e^-10. The sampled loop (force held over
    dt, left-rectangle integral) is the continuous loop with a delay of dt/2 on the PD
    part and dt on the integral part; first-order perturbation of the characteristic
    equation moves the pole by dlam = (dt/2) lam (Kd lam^2 + Kp lam + 2 Ki) / P'(lam)
    (1.3 % of the rate at dt = 0.1 ms). So: the rate matches the continuous pole within
    2 %, and the delay-corrected pole within 0.1 % (what is left: O(dt^2), the
    0.2 % stiffness nonlinearity, the fit).
    """
    dt = 1e-4
    kp, ki, kd = 720.0, 3100.0, 8.0
    spec = ReferenceSpec(
        hold_force_fraction=1e-3, hold_start=0.1, corner_width=0.05,
        hold_end=14.0, ramp_down_end=15.0, t_final=15.0,
    )
    sc = Scenario(reference_spec=spec, conventions=Conventions(sample_period=dt))
    tis = sc.tissue
    p0 = sc.reference.hold_position
    k = tis.alpha * tis.beta * np.exp(tis.beta * p0)
    m, d = tis.mass, tis.damping
    roots = np.roots([m, d + kd, k + kp, ki])
    lam = roots[np.argmax(roots.real)]
    lam = lam if lam.imag > 0 else np.conj(lam)
    assert lam.imag > 0  # the dominant pole is the complex pair

    # the continuous PID of the polynomial: derivative from the velocity, no filter
    r = run(PID(gains=PIDGains(kp, ki, kd), derivative="velocity", derivative_filter=0.0), sc, backend="ode")
    e = r.x[:, 0] - p0
    h = 5e-3
    stride = int(round(h / dt))
    s = e[int(round(5.0 / dt)) : int(round(13.9 / dt)) : stride]
    X = np.stack([s[1:-1], s[:-2]], axis=1)
    c, *_ = np.linalg.lstsq(X, s[2:], rcond=None)
    z = np.roots([1.0, -c[0], -c[1]]).astype(complex)
    est = np.log(z[np.argmax(z.imag)]) / h

    assert abs(est.real - lam.real) < 0.02 * abs(lam.real)
    assert abs(est.imag - lam.imag) < 1e-3 * abs(lam.imag)
    dP = 3 * m * lam**2 + 2 * (d + kd) * lam + (k + kp)
    lam_dt = lam + 0.5 * dt * lam * (kd * lam**2 + kp * lam + 2 * ki) / dP
    assert abs(est.real - lam_dt.real) < 1e-3 * abs(lam.real)
    # and the correction is real: the simulation is closer to lam_dt than to lam
    assert abs(est.real - lam_dt.real) < 0.1 * abs(est.real - lam.real)


NOISY = Scenario(conventions=Conventions(sample_period=1e-3)).with_noise(5.0, 5.0, seed=7)


@pytest.mark.parametrize(
    "options",
    [PIDOptions(), PIDOptions(derivative="difference", derivative_filter=2e-3, anti_windup=False)],
)
def test_plain_and_compiled_paths_agree(options):
    """Same law function on the same arrays; numba may contract a*b+c into an FMA and uses its
    own exp, so the paths differ at round-off: 1e-12 relative to the signal's scale (the
    stable loop does not amplify a per-step difference of ~1e-16)."""
    a = run(PID(options=options), NOISY, fast=True)
    b = run(PID(options=options), NOISY, fast=False)
    assert (a.path, b.path) == ("fast", "plain")
    assert np.max(np.abs(a.x - b.x)) <= 1e-12 * np.max(np.abs(a.x))
    assert np.max(np.abs(a.u_cmd - b.u_cmd)) <= 1e-12 * np.max(np.abs(a.u_cmd))
    assert a.cost.total == pytest.approx(b.cost.total, rel=1e-12)


def test_ode_and_mujoco_agree():
    """MuJoCo's RK4 with the tissue callback at each stage is the ODE's RK4: they differ by
    round-off per step, bounded by 10 x steps x eps x |x| (10 s at 1 ms: 1e4 steps)."""
    sc = replace(NOISY, reference_spec=ReferenceSpec(t_final=10.0))
    a = run(PID(), sc, backend="ode")
    b = run(PID(), sc, backend="mujoco")
    bound = 10 * sc.n_samples * EPS * np.max(np.abs(a.x))
    assert np.max(np.abs(a.x - b.x)) <= bound
    assert a.cost.total == pytest.approx(b.cost.total, rel=1e-9)
