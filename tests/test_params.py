import math

import pytest

from graspsim.errors import ConfigError
from graspsim.params import CostWeights, TissueParams


def test_paper_maxima_follow_from_the_force_law():
    # Sec. V: 50 N holds 73.24 mm; Eq. 25: rho = (73.24e-3 / 50)^2 = 2.1456e-6
    t = TissueParams()
    assert t.max_position == pytest.approx(math.log(3.0) / 15.0, rel=1e-15)
    assert round(t.max_position * 1e3, 2) == 73.24
    assert CostWeights().rho(t) == pytest.approx(2.1456e-6, rel=1e-4)  # paper rounds to 5 digits


@pytest.mark.parametrize("field", ["mass", "damping", "alpha", "beta", "peak_force"])
@pytest.mark.parametrize("bad", [0.0, -1.0, float("nan"), float("inf")])
def test_bad_tissue_values_are_refused_by_name(field, bad):
    with pytest.raises(ConfigError) as err:
        TissueParams(**{field: bad})
    assert f"tissue.{field}" in str(err.value) and "allowed" in str(err.value)
