"""The benchmark's tasks, population and scorecard (no closed-loop runs here: see test_plugins.py).

A task's definition is pinned by its fingerprint per version: changing a task without a new
version fails here, so results of different definitions can never share a version.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from graspsim.benchmark import BUILTIN_SUITE, plan
from graspsim.benchmark.population import POPULATION_SIZE, RANGES, population
from graspsim.benchmark.scorecard import score_cell, summarize_task
from graspsim.benchmark.tasks import TASKS, fingerprint, parse_tasks, task
from graspsim.errors import ConfigError
from graspsim.experiments import stats
from graspsim.experiments.specs import ControllerSpec

FINGERPRINTS = {
    ("paper", 1): ("ff58a3d5f6d89240", "2d0c36ec92b93009"),
    ("noise-plane", 1): ("29dad6a860240a77", "6c6027cf15158525"),
    ("stiffness", 1): ("9f81b89706a3df68", "980fa51222f1054b"),
    ("viscoelastic", 1): ("113a2368e91732f9", "e9a21ad73227df9c"),
    ("patients", 1): ("ca9048ec13d572e6", "6f9d3e50e5218f24"),
}
"""(full, quick) fingerprint of every task version. A new definition is a new version: add it here."""

SIZES = {"paper": (4, 10), "noise-plane": (36, 5), "stiffness": (25, 5), "viscoelastic": (25, 5), "patients": (50, 2)}
"""(scenarios, seeds) of each task at full size, as the suite is specified."""


@pytest.mark.parametrize("name, version", sorted(FINGERPRINTS))
def test_a_task_definition_does_not_change_under_its_version(name, version):
    t = TASKS[name][version]
    assert (fingerprint(t), fingerprint(t, quick=True)) == FINGERPRINTS[(name, version)]


def test_every_task_version_is_pinned():
    assert {(n, v) for n, vs in TASKS.items() for v in vs} == set(FINGERPRINTS)


@pytest.mark.parametrize("name", sorted(SIZES))
def test_full_sizes_are_the_specified_ones_and_quick_is_a_subset(name):
    t = task(name)
    pid = [ControllerSpec("pid")]
    full, quick = t.units(pid), t.units(pid, quick=True)
    assert (len(full), len(full[0].plan.seeds)) == SIZES[name]
    full_keys = {k for u in full for k in u.plan.keys()}
    quick_keys = {k for u in quick for k in u.plan.keys()}
    assert quick_keys < full_keys  # the quick runs are reused by the full benchmark


def test_the_version_enters_every_run_key():
    t = task("paper")
    spec = [ControllerSpec("pid")]
    k1 = t.units(spec)[0].plan.keys()
    k2 = replace(t, version=2).units(spec)[0].plan.keys()
    assert not set(k1) & set(k2)


def test_keys_do_not_depend_on_the_other_controllers():
    """So a built-in's stored runs are reused when another controller joins the benchmark."""
    t = task("stiffness")
    alone = t.units([ControllerSpec("pid")], quick=True)
    beside = t.units([ControllerSpec("fldb"), ControllerSpec("pid")], quick=True)
    pid = ControllerSpec("pid")
    for a, b in zip(alone, beside):
        cell = a.plan.cells[0]
        assert [a.plan.key(pid, cell, s) for s in a.plan.seeds] == [b.plan.key(pid, cell, s) for s in b.plan.seeds]


def test_task_refs_and_their_refusals():
    assert [t.ref for t in parse_tasks(None)] == [f"{n}@1" for n in TASKS]
    assert [t.name for t in parse_tasks("paper, patients@1")] == ["paper", "patients"]
    with pytest.raises(ConfigError, match="allowed: one of paper"):
        parse_tasks("surgery")
    with pytest.raises(ConfigError, match="paper@1"):
        parse_tasks("paper@2")
    assert [t.ref for t in parse_tasks("paper,paper@1")] == ["paper@1"]  # the same task, once
    with pytest.raises(ConfigError, match="--damage-threshold"):
        plan(parse_tasks("paper"), [ControllerSpec("pid")], damage_threshold=0.0)
    with pytest.raises(ConfigError, match="--patients"):
        plan(parse_tasks("patients"), [ControllerSpec("pid")], patients=0)


def test_the_population_is_fixed_documented_and_a_prefix_of_itself():
    ps = population()
    assert len(ps) == POPULATION_SIZE
    assert population(7) == ps[:7] and population() == ps  # drawn once: the same patients every time
    for name, (_, lo, hi) in RANGES.items():
        v = np.array([getattr(p, name) for p in ps])
        assert v.min() >= lo and v.max() <= hi, name
    # the documented hold range: half the peak force between 18 and 110 mm of squeeze
    holds = [p.scenario(task("paper").units([ControllerSpec("pid")])[0].plan.scenario).reference.hold_position
             for p in ps]
    assert 0.018 <= min(holds) and max(holds) <= 0.110
    sc = ps[0].scenario(task("paper").units([ControllerSpec("pid")])[0].plan.scenario)
    assert sc.plant_record.model == "qlv" and sc.belief.alpha == 25.0 and sc.belief.beta == 15.0
    assert math.isclose(sum(sc.plant_record.g), ps[0].relaxation, rel_tol=1e-12)


def test_five_seeds_can_reach_significance():
    """The one-sided paired test's smallest p with 5 seeds is 2^-5 = 0.031 < alpha = 0.05."""
    best = [1.0, 2.0, 3.0, 4.0, 5.0]
    t = stats.near_test([1.01 * b for b in best], best, factor=1.1)
    assert t.p_value == pytest.approx(2.0 ** -5, rel=1e-12) and t.significant


def _rows(name, js, status="ok"):
    return [{"controller": name, "seed": s, "J_measured": j, "status": status, "message": "", "peak_force_N": 26.0,
             "time_above_s": 0.0, "cpu_time_s": 0.1} for s, j in enumerate(js)]


def test_score_cell_ratios_test_and_a_failed_controller():
    """A is best; B is 5 % worse on every seed (within, significant); C is 3x worse; D failed (inf)."""
    a = [1.0, 2.0, 3.0, 4.0, 5.0]
    per = {"A": _rows("A", a), "B": _rows("B", [1.05 * x for x in a]), "C": _rows("C", [3 * x for x in a]),
           "D": _rows("D", [math.inf] * 5, status="controller_error")}
    cell = score_cell(per, ["A", "B", "C", "D"], pairing="seed", hold_force=25.0)
    c = cell["controllers"]
    assert cell["winner"] == "A" and c["A"]["win"] and c["A"]["ratio"] == 1.0
    assert c["B"]["ratio"] == pytest.approx(1.05, rel=1e-12) and c["B"]["best_or_within"]
    assert c["C"]["ratio"] == pytest.approx(3.0, rel=1e-12) and not c["C"]["best_or_within"]
    assert math.isinf(c["D"]["ratio"]) and c["D"]["failed"] == 5 and not c["D"]["best_or_within"]
    assert c["A"]["overshoot_mean_N"] == pytest.approx(1.0) and math.isnan(c["D"]["peak_force_mean_N"])
    summ = summarize_task([{"cell": {"x": 1}, **cell}], ["A", "B", "C", "D"])
    assert summ["B"]["coverage"] == 1 and summ["C"]["coverage"] == 0 and math.isinf(summ["D"]["geomean_ratio"])
    assert summ["A"]["wins"] == 1 and summ["D"]["failed"] == 5


def test_patients_pair_by_patient():
    """Two seeds per patient: a patient's J is their mean, and the test runs over the patients."""
    rows = {"A": [], "B": []}
    for u in range(6):
        for s in range(2):
            rows["A"].append({**_rows("A", [1.0 + u])[0], "seed": s, "unit": u})
            rows["B"].append({**_rows("B", [2.0 + u + s])[0], "seed": s, "unit": u})
    cell = score_cell(rows, ["A", "B"], pairing="unit", hold_force=25.0)
    assert cell["n_paired"] == 6
    assert cell["controllers"]["B"]["mean_J"] == pytest.approx(np.mean([2.5 + u for u in range(6)]))


def test_the_builtin_suite_is_registered():
    from graspsim.controllers import available

    assert set(BUILTIN_SUITE) <= set(available())


def test_safety_figures_follow_the_force_law(short):
    """On the exponential plant the force is monotone in the position, so the peak force is the law at
    the deepest squeeze; with a threshold at 90 % of the hold force, the time above it lies between
    the hold's length and the whole ramp-hold-ramp (a tracking controller, no noise)."""
    from graspsim.controllers import make
    from graspsim.experiments.runs import safety
    from graspsim.runner import run

    rollout = run(make("fldb"), short)
    t = short.tissue
    hold = short.reference_spec.hold_force_fraction * t.peak_force
    fig = safety(rollout, short, damage_threshold=0.9 * hold)
    p_max = rollout.x[:-1, 0].max()
    assert fig["peak_force_N"] == pytest.approx(t.alpha * math.expm1(t.beta * p_max), rel=1e-12)
    r = short.reference_spec
    assert r.hold_end - r.hold_start <= fig["time_above_s"] <= r.ramp_down_end - r.ramp_up_start
    assert safety(rollout, short)["time_above_s"] == 0.0  # never above the 50 N full scale


def test_a_relaxing_tissue_pushes_back_less_than_its_elastic_law(short):
    """On QLV the measured force includes the relaxed states: below the elastic response at the same squeeze."""
    from graspsim import tissues
    from graspsim.controllers import make
    from graspsim.experiments.runs import safety
    from graspsim.runner import run

    qlv = replace(short, plant_tissue=tissues.make("qlv", alpha=short.tissue.alpha, beta=short.tissue.beta))
    rollout = run(make("feedforward"), qlv)
    p_max = rollout.x[:-1, 0].max()
    elastic = short.tissue.alpha * math.expm1(short.tissue.beta * p_max)
    assert safety(rollout, qlv)["peak_force_N"] < elastic
