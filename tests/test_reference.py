import numpy as np
import pytest

from graspsim.errors import ConfigError
from graspsim.params import TissueParams
from graspsim.reference import Reference, ReferenceSpec


def test_paper_reference_shape():
    ref = Reference(ReferenceSpec(), TissueParams())
    t = np.linspace(0, 20, 200001)
    p, v, a = ref.evaluate(t)
    hold = (t >= 1.0) & (t <= 9.0)
    assert np.all(p[hold] == pytest.approx(ref.hold_position, abs=1e-15))
    assert np.all(ref.steady_input(t[hold]) == pytest.approx(25.0, rel=1e-12))  # 50 % of 50 N (Eq. 5)
    assert np.all(p[t >= 10.0] == 0.0) and p[0] == 0.0


@pytest.mark.parametrize("shape", ["cosine", "parabolic"])
def test_velocity_and_acceleration_are_the_exact_derivatives(shape):
    # integrate the acceleration and the velocity by the trapezoid rule: exact up to
    # O(dt^2 x jerk) per step, or a_max dt / 2 once per jump of a parabolic blend
    ref = Reference(ReferenceSpec(corner_shape=shape), TissueParams())
    t = np.linspace(0, 20, 400001)
    p, v, a = ref.evaluate(t)
    dt = t[1] - t[0]
    V = ref.hold_position / (1.0 - 0.3)  # cruise velocity of a 1-s ramp with 0.3-s blends
    a_max = V * np.pi / 0.6 if shape == "cosine" else V / 0.3
    assert np.max(np.abs(a)) == pytest.approx(a_max, rel=1e-6)
    v_int = np.concatenate([[0.0], np.cumsum(0.5 * (a[1:] + a[:-1]) * dt)])
    p_int = np.concatenate([[0.0], np.cumsum(0.5 * (v[1:] + v[:-1]) * dt)])
    np.testing.assert_allclose(v_int, v, atol=4 * 0.5 * a_max * dt)
    np.testing.assert_allclose(p_int, p, atol=1e-9)
    assert np.max(np.abs(np.diff(v))) <= a_max * dt * 1.0001  # continuous velocity
    if shape == "cosine":  # continuous acceleration: steps bounded by the jerk V pi^2 / (2 tb^2)
        assert np.max(np.abs(np.diff(a))) <= V * np.pi**2 / (2 * 0.3**2) * dt * 1.0001


@pytest.mark.parametrize(
    "kw, field",
    [({"corner_width": 0.6}, "corner_width"), ({"hold_start": -1.0}, "hold_start"),
     ({"hold_force_fraction": 1.5}, "hold_force_fraction"), ({"t_final": 5.0}, "t_final"),
     ({"corner_shape": "square"}, "corner_shape")],
)
def test_bad_reference_is_refused_by_name(kw, field):
    with pytest.raises(ConfigError, match=field):
        ReferenceSpec(**kw)
