"""The Fisher information of Prony fractions along a grasp (graspsim.experiments.prony)."""

from __future__ import annotations

import numpy as np
import pytest

from graspsim.errors import ConfigError
from graspsim.experiments import prony
from graspsim.presets import Scenario
from graspsim.reference import ReferenceSpec

SHORT = ReferenceSpec(hold_start=0.5, hold_end=2.0, ramp_down_end=2.5, corner_width=0.1, t_final=3.0)


@pytest.fixture(scope="module")
def result():
    return prony.information(Scenario(reference_spec=SHORT), [0.3, 1000.0], [0.2, 0.2], 5.0)


def test_information_is_symmetric_positive_semidefinite(result):
    for key in ("equation_error", "output_error"):
        info = np.array(result[key])
        np.testing.assert_allclose(info, info.T, rtol=1e-12, atol=0.0)
        assert np.min(np.linalg.eigvalsh(info)) >= -1e-9 * np.max(np.abs(info))


def test_a_term_slower_than_the_grasp_cannot_be_told_from_the_elastic_law(result):
    """A physical limit, not a snapshot: a term with tau = 1000 s barely relaxes in 3 s, so its
    z stays at F_e and phi = z - F_e ~ F_e t / tau: its information is below 1e-3 of the 0.3-s
    term's, by both measures (the ratio is (t/tau)^2 ~ 1e-5 for the equation error)."""
    for key in ("equation_error", "output_error"):
        info = np.array(result[key])
        assert info[1, 1] < 1e-3 * info[0, 0], (key, info[1, 1], info[0, 0])
    lb = result["std_lower_bound"]
    assert lb[1] > 10 * lb[0]


def test_bad_basis_is_refused():
    with pytest.raises(ConfigError, match="one fraction per time constant"):
        prony.information(Scenario(reference_spec=SHORT), [0.3, 1.0], [0.2], 5.0)
    with pytest.raises(ConfigError, match=r"tau\[0\]"):
        prony.information(Scenario(reference_spec=SHORT), [0.0], [0.2], 5.0)
