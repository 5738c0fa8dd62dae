import numpy as np
import pytest

from graspsim.params import TissueParams
from graspsim.tissues import exponential as tissue


def test_numpy_and_casadi_dynamics_agree_on_random_states():
    # same source evaluated two ways: agreement to a few ulps of the largest term
    t = TissueParams()
    f = tissue.casadi_dynamics(t)
    rng = np.random.default_rng(1)
    for _ in range(200):
        x = np.array([rng.uniform(-0.02, 0.08), rng.uniform(-0.2, 0.2)])
        u = rng.uniform(-60, 60)
        np.testing.assert_allclose(np.array(f(x, u)).ravel(), tissue.dynamics(x, u, t), rtol=1e-13, atol=1e-12)


def test_steady_position_inverts_steady_input():
    t = TissueParams()
    u = np.linspace(0, 50, 11)
    np.testing.assert_allclose(
        tissue.steady_input(tissue.steady_position(u, t.alpha, t.beta), t.alpha, t.beta), u, atol=1e-12
    )
    # half the peak force is held at ln(2)/15 = 46.21 mm (Sec. II-B, Fig. 2)
    assert tissue.steady_position(25.0, t.alpha, t.beta) * 1e3 == pytest.approx(46.21, abs=5e-3)


def test_stiffness_is_the_derivative_of_the_force():
    # central difference, error O(h^2 * beta^3 alpha e^{beta p}) ~ 1e-6 relative at h = 1e-5
    t = TissueParams()
    p = np.linspace(-0.01, 0.07, 9)
    h = 1e-5
    fd = (tissue.tissue_force(p + h, t.alpha, t.beta) - tissue.tissue_force(p - h, t.alpha, t.beta)) / (2 * h)
    np.testing.assert_allclose(tissue.tissue_stiffness(p, t.alpha, t.beta), fd, rtol=1e-6)
