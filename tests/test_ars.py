"""graspsim train: Augmented Random Search on a linear policy, seeded, resumable, and scored."""

from __future__ import annotations

import json

import numpy as np
import pytest

from graspsim.cli import main
from graspsim.controllers.policy.linear import LinearPolicy
from graspsim.errors import ConfigError
from graspsim.learning.ars import ARSSettings, train

TINY = ARSSettings(rollouts=12, directions=2, top=1, evaluation_episodes=2, evaluate_every=1, population_size=5)


def test_the_same_seed_gives_the_same_policy_and_another_seed_another():
    a = train(TINY).policy.theta
    b = train(TINY).policy.theta
    np.testing.assert_array_equal(a, b)
    c = train(ARSSettings(**{**TINY.__dict__, "seed": 1})).policy.theta
    assert not np.array_equal(a, c)


def test_an_interrupted_training_resumes_to_the_same_policy(tmp_path):
    full = train(TINY)
    whole = full.policy.theta
    ck = tmp_path / "ck.json"
    calls = []

    def stop_after_two(row):
        calls.append(row)
        if len(calls) == 2:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        train(TINY, checkpoint=ck, progress=stop_after_two)
    assert json.loads(ck.read_text())["iteration"] == 1
    resumed = train(TINY, checkpoint=ck)
    np.testing.assert_array_equal(resumed.policy.theta, whole)
    assert resumed.curve == full.curve  # the interrupted evaluation made again
    assert resumed.rollouts == TINY.iterations * 2 * TINY.directions


def test_random_search_improves_on_the_feedforward_start():
    # the start, u = u_r, has no feedback and its J is set by the tissue's mismatch; 5 iterations
    # of 16 rollouts find feedback gains (measured: geometric-mean J 2.5e-2 -> 1.0e-2)
    res = train(ARSSettings(rollouts=80, evaluate_every=5))
    first, last = res.curve[0]["geomean_J"], res.curve[-1]["geomean_J"]
    assert last < 0.8 * first


def test_bad_settings_are_refused():
    with pytest.raises(ConfigError, match="top"):
        ARSSettings(directions=2, top=3)
    with pytest.raises(ConfigError, match="rollouts"):
        ARSSettings(rollouts=4, directions=8)
    with pytest.raises(ConfigError, match="step_size"):
        ARSSettings(step_size=0.0)


def test_train_writes_a_policy_that_the_benchmark_scores(tmp_path, capsys):
    out = tmp_path / "train"
    assert main(["train", "--rollouts", "16", "--directions", "8", "--top", "2", "--benchmark", "none",
                 "--out", str(out)]) == 0
    for name in ("policy.json", "learning_curve.csv", "learning_curve.png"):
        assert (out / name).is_file()
    assert not (out / ".train_checkpoint.json").exists()
    pol = LinearPolicy.load(out / "policy.json")
    assert pol.metadata["rollouts"] == 16
    spec = f"policy@path={out / 'policy.json'}"
    bench = tmp_path / "bench"
    assert main(["benchmark", "--controller", spec, "--controllers", "pid", "--tasks", "paper", "--quick",
                 "--out", str(bench), "--no-progress"]) == 0
    card = json.loads((bench / "scorecard.json").read_text())
    assert spec in card["controllers"]
    row = card["tasks"][0]["per_controller"][spec]
    assert row["coverage"] >= 0 and np.isfinite(row["geomean_ratio"])
