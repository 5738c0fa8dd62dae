"""Learners and their known-model twins: ``NAME@model=truth`` is the learner with its learning off.

A learner's twin has the same information (estimator, measurements, assumed noise levels) and the
same re-plan interval, its model fixed at the truth. The no-free-lunch property: with the model
equal to the truth no learner beats its twin beyond the noise of the seeds.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy import stats

from graspsim import tissues
from graspsim.controllers import make
from graspsim.controllers.estimation.identification import JointEKFSettings
from graspsim.controllers.feedback.fldb import FLDB
from graspsim.controllers.feedback.fldb_adaptive import AdaptiveFLDB
from graspsim.controllers.mpc.adaptive import AdaptiveMPC
from graspsim.controllers.mpc.nominal import MPC
from graspsim.controllers.mpc.robust import RobustMPC
from graspsim.experiments.grammar import parse_spec
from graspsim.presets import Scenario
from graspsim.reference import ReferenceSpec
from graspsim.runner import run

# A 3-s ramp-hold-ramp (0.6-s ramps, 1.6-s hold): the paper's shape at 15 % of its length, so
# that 80 paired closed-loop runs of 10-ms re-planning MPC fit in CI's slow stage.
NFL_REFERENCE = ReferenceSpec(hold_start=0.6, hold_end=2.2, ramp_down_end=2.8, corner_width=0.1, t_final=3.0)
SHORT = ReferenceSpec(hold_start=0.3, hold_end=0.6, ramp_down_end=0.9, corner_width=0.1, t_final=1.0)


def _spec(text: str):
    return parse_spec(text)


def test_at_model_truth_a_learner_runs_its_twin():
    """The twins, by what they are: same plan options and re-plan interval, the state EKF of the
    learner's joint EKF settings (with the velocity where measured), learning off."""
    tw = _spec("mpc-adaptive@applied_horizon=0.02@ekf.input_std=0.7@model=truth").make()
    assert type(tw) is MPC and tw.estimator == "ekf"
    assert tw.applied_horizon == 0.02 and tw.ekf.input_std == 0.7 and tw.ekf.use_velocity is None
    assert isinstance(_spec("mpc-adaptive").make(), AdaptiveMPC)  # without @model=truth: the learner

    assert type(_spec("fldb-adaptive@settling_time=0.2@model=truth").make()) is FLDB
    assert _spec("fldb-adaptive@settling_time=0.2@model=truth").make().options.settling_time == 0.2
    est = _spec("fldb-adaptive@state_feedback=estimate@model=truth").make()
    assert type(est) is AdaptiveFLDB and est.ekf.learn is False and est.probe.signal == "none"

    # mpc-adaptive's defaults re-plan every 10 ms to convergence: its twin is mpc_fast, option for option
    twin, fast = _spec("mpc-adaptive@model=truth").make(), _spec("mpc_fast@model=truth").make()
    def settings(c):
        return {k: v for k, v in c.info().items() if k != "name"}

    assert settings(twin) == settings(fast)
    assert twin.transcription == fast.transcription
    # the learner of memory has the same twin: the known law (a QLV truth's too) and the state EKF
    memory = _spec("mpc-adaptive@ekf.relaxation_basis=[0.1,1,10]@model=truth").make()
    assert type(memory) is MPC and settings(memory) == settings(twin)

    rob = _spec("mpc-robust-adaptive@model=truth").make()
    assert type(rob) is RobustMPC and rob.estimator == "ekf" and rob.adapt is False
    assert rob.applied_horizon == 0.1  # mpc-robust-adaptive's re-plan interval, not mpc-robust's 1 s
    # not learners: @model=truth only gives them the truth
    assert type(_spec("mpc@model=truth").make()) is MPC
    assert _spec("mpc-robust@model=truth").make().estimator == "ekf"


@pytest.fixture(scope="module")
def noisy_short():
    return Scenario(reference_spec=SHORT).with_noise(5.0, 5.0, seed=3)


def test_mpc_adaptive_with_learning_off_is_its_twin(noisy_short):
    """``mpc-adaptive`` whose joint EKF does not learn plans on exp(ln alpha) = alpha (an ulp off)
    from the state EKF's estimate (equal to round-off, ``test_estimators.py``): the twin's plans
    to the solver's tolerance (tol 1e-10 on the NLP), so J to 1e-6 relative."""
    sc = noisy_short
    frozen = run(make("mpc-adaptive", ekf=JointEKFSettings(learn=False)), sc).cost.total
    twin = run(_spec("mpc-adaptive@model=truth").make(), sc.with_known_model()).cost.total
    assert frozen == pytest.approx(twin, rel=1e-6)
    learner = run(make("mpc-adaptive"), sc).cost.total
    assert learner != pytest.approx(twin, rel=1e-6)  # learning on is another controller


def test_fldb_adaptive_with_learning_off_is_fldb(noisy_short):
    """Eq. 8 on the measured state with parameters that never move (an ulp from the model's): fldb's
    force to ~1e-12 at every sample, so J to 1e-9."""
    sc = noisy_short
    frozen = run(make("fldb-adaptive", ekf=JointEKFSettings(learn=False)), sc).cost.total
    twin = run(_spec("fldb-adaptive@model=truth").make(), sc.with_known_model()).cost.total
    assert frozen == pytest.approx(twin, rel=1e-9)


def _paired(learner: str, sc_of, seeds=range(10)):
    jl, jt = [], []
    for seed in seeds:
        sc = sc_of(seed)
        jl.append(run(_spec(learner).make(), sc).cost.total)
        jt.append(run(_spec(learner + "@model=truth").make(), sc.with_known_model()).cost.total)
    return np.array(jl), np.array(jt)


TRUTHS = {
    "exponential": lambda: {},
    "qlv": lambda: {"plant_tissue": tissues.make("qlv")},
}


@pytest.mark.slow
@pytest.mark.parametrize("noise", [(5.0, 5.0), (1.0, 1.0)], ids=["5-5", "1-1"])
@pytest.mark.parametrize("truth", sorted(TRUTHS))
def test_no_learner_beats_its_twin(truth, noise):
    """No free lunch: over 10 paired seeds (the same noise streams for both), ``mpc-adaptive`` is
    not better than its twin by a one-sided paired t-test at the 1 % level. On the exponential
    truth the learner's model starts at the truth and can only wander; on the QLV truth the
    learner has the exponential law (it cannot learn memory) and the twin the QLV law itself.
    If this fails, the twin has less information than the learner, or the estimator is wrong.
    """
    def sc_of(seed):
        return Scenario(reference_spec=NFL_REFERENCE, **TRUTHS[truth]()).with_noise(*noise, seed=seed)

    jl, jt = _paired("mpc-adaptive", sc_of)
    p = stats.ttest_rel(jl, jt, alternative="less").pvalue
    assert p >= 0.01, (truth, noise, jl / jt)


MEMORY = "mpc-adaptive@ekf.relaxation_basis=[0.5,5]"
"""The learner of memory on the QLV truth's own time constants: it can learn the truth exactly."""


@pytest.mark.slow
def test_the_memory_learner_does_not_beat_its_twin():
    """The same property for ``mpc-adaptive`` learning a relaxation, on the QLV truth at 5 %/5 %:
    its fractions start at 0 and are learned; the twin knows the QLV law and the internal states'
    filter. (At 1 %/1 % and on the exponential truth the paired runs of the plain learner above
    already cover the filter and the twin; this one adds the memory's plans.)"""
    def sc_of(seed):
        return Scenario(reference_spec=NFL_REFERENCE, **TRUTHS["qlv"]()).with_noise(5.0, 5.0, seed=seed)

    jl, jt = _paired(MEMORY, sc_of)
    p = stats.ttest_rel(jl, jt, alternative="less").pvalue
    assert p >= 0.01, jl / jt


@pytest.mark.slow
@pytest.mark.parametrize("noise", [(5.0, 5.0), (1.0, 1.0)], ids=["5-5", "1-1"])
def test_fldb_adaptive_does_not_beat_fldb_knowing_the_tissue(noise):
    """The same property for the feedback learner on the exponential truth (the twin is ``fldb``)."""
    def sc_of(seed):
        return Scenario(reference_spec=NFL_REFERENCE).with_noise(*noise, seed=seed)

    jl, jt = _paired("fldb-adaptive", sc_of)
    p = stats.ttest_rel(jl, jt, alternative="less").pvalue
    assert p >= 0.01, (noise, jl / jt)
