"""mpc-robust-adaptive: the scenario tree re-centred on the joint EKF's estimate.

Truths we did not write: ``mpc-adaptive``'s own plans (a tree of scenarios all equal to the
estimate is S copies of its NLP), the Mahalanobis distance of the scenarios under the estimate's
covariance (the grid's points at +-k sigma on its principal axes), and ``mpc-robust`` on the fixed
grid before an adaptive run re-bound the cached tree.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from graspsim.controllers import make
from graspsim.controllers.estimation.identification import ident_covariance
from graspsim.controllers.estimation.joint_ekf import NMAX
from graspsim.controllers.estimation.joint_ekf import STATE as JOINT
from graspsim.errors import ConfigError
from graspsim.params import TissueParams
from graspsim.presets import Scenario
from graspsim.reference import ReferenceSpec
from graspsim.runner import run

SHORT = ReferenceSpec(hold_start=0.5, hold_end=1.0, ramp_down_end=1.5, corner_width=0.1, t_final=2.0)
TRUTH = TissueParams(alpha=60.0)
MODEL = TissueParams(alpha=25.0)


def test_equal_scenarios_are_mpc_adaptive():
    """Three scenarios at factor 1: every re-plan's tree is three copies of mpc-adaptive's NLP on the
    same estimate (both from the joint EKF), so one optimum.

    mpc-adaptive by IPOPT to tol = 1e-10 (scaled objective ~ 1), the tree's warm re-plans by Newton
    SQP to a step <= 1e-5 (quadratic: the point within ~1e-12): J to 1e-9 relative and the plans'
    forces to 1e-7 N, as ``mpc-robust``'s equal-scenario test. Truth 60 N, model 25 N, 5 %/5 %: the
    model moves from plan to plan, and so does every scenario.
    """
    sc = Scenario(reference_spec=SHORT, tissue=TRUTH, model=MODEL).with_noise(5.0, 5.0, seed=1)
    a = make("mpc-adaptive", applied_horizon=0.1, solver="ipopt")
    ra = run(a, sc, fast=False)
    b = make("mpc-robust-adaptive", scenarios=((1, 1), (1, 1), (1, 1)))
    rb = run(b, sc, fast=False)
    assert rb.cost.total == pytest.approx(ra.cost.total, rel=1e-9)
    assert len(a.plans) == len(b.plans) == 20
    assert max(float(np.max(np.abs(p - q))) for p, q in zip(a.plans, b.plans)) <= 1e-7
    ma = [s["model"]["alpha"] for s in a.info()["solves"]]
    mb = [s["model"]["alpha"] for s in b.info()["solves"]]
    assert mb == pytest.approx(ma, rel=1e-12) and abs(mb[-1] - TRUTH.alpha) < abs(mb[0] - TRUTH.alpha)
    assert rb.controller_info["estimates"]["alpha"] == pytest.approx(ra.controller_info["estimates"]["alpha"], rel=1e-9)


def _state_with_covariance(ctrl, cov_ln):
    """The controller's joint EKF state with the covariance of (ln alpha, ln beta) set to ``cov_ln``."""
    s = ctrl._state.copy()
    for i in range(2):
        for j in range(2):
            s[JOINT.P + (2 + i) * NMAX + (2 + j)] = cov_ln[i][j]
    return s


def test_scenarios_sit_at_k_sigma_on_the_principal_axes():
    """The 3 x 3 grid about the estimate: with Sigma the covariance of (ln alpha, ln beta), the
    offsets o_s = ln(theta_s / theta_hat) have o^T Sigma^-1 o = k^2 at the four axis points and 2 k^2 at
    the corners (k = 2), the nominal scenario is the estimate, and the offsets' principal axes are
    Sigma's eigenvectors (a strongly correlated Sigma, as after the hold); checked to 1e-9 (round-off
    of a 2 x 2 eigendecomposition). A Sigma wider than the grid is capped at the grid's own factors."""
    sc = Scenario(reference_spec=SHORT, tissue=TRUTH, model=MODEL)
    c = make("mpc-robust-adaptive")
    c.check(sc)
    c.reset(sc.for_controllers())
    sd = np.array([0.05, 0.08])
    rho = -0.95
    cov = np.array([[sd[0] ** 2, rho * sd[0] * sd[1]], [rho * sd[0] * sd[1], sd[1] ** 2]])
    s = _state_with_covariance(c, cov)
    C = np.zeros((3, 3))
    ident_covariance(c._params, s, C)
    models = c.scenario_models(s)
    a_hat, b_hat = math.exp(s[2]), math.exp(s[3])
    assert (models[0].alpha, models[0].beta) == pytest.approx((a_hat, b_hat), rel=1e-12)
    off = np.array([[math.log(m.alpha / a_hat), math.log(m.beta / b_hat)] for m in models])
    d2 = np.einsum("si,ij,sj->s", off, np.linalg.inv(cov), off)
    unit = np.log(np.array(c.grid)) / math.log(2.0)  # the grid's points in [-1, 1]^2
    n_axes = np.count_nonzero(unit, axis=1)
    assert np.allclose(d2, 4.0 * n_axes, rtol=1e-9, atol=1e-12)
    # the wide case: the prior's 0.7 in ln (2 sigma = 1.4 > ln 2) gives the grid's own 0.5 .. 2 factors
    wide = c.scenario_models(_state_with_covariance(c, [[0.49, 0.0], [0.0, 0.49]]))
    got = sorted((round(m.alpha / a_hat, 9), round(m.beta / b_hat, 9)) for m in wide)
    assert got == sorted((round(a, 9), round(b, 9)) for a, b in c.grid)


def test_fixed_grid_run_is_unchanged_by_an_adaptive_run_before_it():
    """The adaptive tree re-binds the cached tree's scenarios at each re-plan; the next fixed-grid
    mpc-robust run on the same grid must see the grid's models again (bit for bit the same J)."""
    sc = Scenario(reference_spec=SHORT, tissue=TRUTH, model=MODEL).with_noise(5.0, 5.0, seed=2)
    opts = dict(applied_horizon=0.5, scenarios=((1, 1), (2, 1), (1, 2)))
    first = run(make("mpc-robust", **opts), sc, fast=False).cost.total
    run(make("mpc-robust-adaptive", **opts), sc, fast=False)
    again = run(make("mpc-robust", **opts), sc, fast=False).cost.total
    assert again == first


def test_bad_input():
    with pytest.raises(ConfigError, match="estimator.*joint_ekf"):
        make("mpc-robust", adapt=True)  # the estimate to re-centre on is the joint EKF's
    with pytest.raises(ConfigError, match="scenario_sigmas"):
        make("mpc-robust-adaptive", scenario_sigmas=0.0)
    with pytest.raises(ConfigError, match="adapt"):
        make("mpc-robust", estimator="joint_ekf", adapt="yes")
