import numpy as np
import pytest

from graspsim.errors import ConfigError
from graspsim.noise import NoiseSpec, draw_noise
from graspsim.params import TissueParams

N = 200_000


def test_noise_levels_match_their_full_scales():
    # the sample std has relative standard error 1/sqrt(2N) = 0.16 %; 1 % is six of them
    t = TissueParams()
    d = draw_noise(NoiseSpec(5.0, 5.0), N, seed=3, tissue=t)
    assert np.std(d.input) == pytest.approx(0.05 * 50.0, rel=0.01)
    assert np.std(d.position) == pytest.approx(0.05 * t.max_position, rel=0.01)
    assert np.std(d.velocity) == pytest.approx(0.05 * t.max_velocity, rel=0.01)
    for s in (d.input, d.position):
        assert abs(np.mean(s)) < 5 * np.std(s) / np.sqrt(N)
    # independent streams: |correlation| below 5 standard errors (1/sqrt(N))
    assert abs(np.corrcoef(d.input, d.position)[0, 1]) < 5 / np.sqrt(N)
    assert abs(np.corrcoef(d.position, d.velocity)[0, 1]) < 5 / np.sqrt(N)


def test_same_seed_same_arrays_other_seed_differs():
    t = TissueParams()
    a = draw_noise(NoiseSpec(1.0, 2.0), 1000, seed=7, tissue=t)
    b = draw_noise(NoiseSpec(1.0, 2.0), 1000, seed=7, tissue=t)
    c = draw_noise(NoiseSpec(1.0, 2.0), 1000, seed=8, tissue=t)
    assert np.array_equal(a.input, b.input) and np.array_equal(a.position, b.position)
    assert not np.array_equal(a.input, c.input)


def test_common_random_numbers_across_levels():
    t = TissueParams()
    a = draw_noise(NoiseSpec(1.0, 1.0), 100, seed=1, tissue=t)
    b = draw_noise(NoiseSpec(4.0, 1.0), 100, seed=1, tissue=t)
    np.testing.assert_allclose(b.input, 4.0 * a.input, rtol=1e-15)


@pytest.mark.parametrize("kw", [{"input_pct": -1.0}, {"output_pct": float("nan")}])
def test_bad_noise_refused(kw):
    with pytest.raises(ConfigError):
        NoiseSpec(**kw)


def test_bad_seed_refused():
    with pytest.raises(ConfigError, match="seed"):
        draw_noise(NoiseSpec(), 10, seed=-1, tissue=TissueParams())


@pytest.mark.parametrize("level", [-1.0, 100.000001, 1e308, float("inf"), float("nan"), True, "5"])
def test_noise_levels_outside_zero_to_full_scale_are_refused(level):
    """Levels are standard deviations in [0, 100] % of full scale: anything else names the range."""
    for kw, field in (({"input_pct": level}, "input_noise"), ({"output_pct": level}, "output_noise")):
        with pytest.raises(ConfigError) as exc:
            NoiseSpec(**kw)
        assert exc.value.field == field and "[0, 100] % of full scale" in str(exc.value)


def test_full_scale_noise_is_allowed_and_scaled():
    """100 % input noise has the peak force as its std (to the sample's 1 % here)."""
    d = draw_noise(NoiseSpec(100.0, 100.0), N, seed=1, tissue=TissueParams())
    assert np.std(d.input) == pytest.approx(50.0, rel=0.01)


def test_cached_draws_are_the_seed_sequence_streams_and_the_callers_arrays_are_their_own():
    """The per-process cache of the standard normals changes no number: the draws are those of
    the seed's two SeedSequence children drawn directly (tolerance 0), and writing into one run's
    noise leaves the next run's draw of the same seed untouched."""
    t = TissueParams()
    a = draw_noise(NoiseSpec(2.0, 3.0), 5000, seed=11, tissue=t)
    ins, outs = np.random.SeedSequence(11).spawn(2)
    z_in = np.random.default_rng(ins).standard_normal(5000)
    z_out = np.random.default_rng(outs).standard_normal((5000, 2))
    np.testing.assert_array_equal(a.input, 0.02 * t.peak_force * z_in)
    np.testing.assert_array_equal(a.position, 0.03 * t.max_position * z_out[:, 0])
    np.testing.assert_array_equal(a.velocity, 0.03 * t.max_velocity * z_out[:, 1])
    a.input[:] = 0.0
    a.position[:] = 0.0
    b = draw_noise(NoiseSpec(2.0, 3.0), 5000, seed=11, tissue=t)
    np.testing.assert_array_equal(b.input, 0.02 * t.peak_force * z_in)
    np.testing.assert_array_equal(b.position, 0.03 * t.max_position * z_out[:, 0])
