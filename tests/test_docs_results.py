"""The docs' results pages carry the numbers of their results files, and --check sees a stale page."""

from __future__ import annotations

import json
import re

from graspsim.report import docs as docs_results

CONDITIONS = {"none": (0.0, 0.0), "input": (5.0, 0.0), "output": (0.0, 5.0), "both": (5.0, 5.0)}
NAMES = ("pid", "fldb")


def _results(scale: float = 1.0) -> dict:
    """A tiny reproduce results.json: made-up means, each one distinct so a mix-up shows."""
    table = {}
    for conv_i, conv in enumerate(("measured", "true")):
        table[conv] = {}
        for ci, (cond, cell) in enumerate(CONDITIONS.items()):
            entries = {}
            for ni, name in enumerate(NAMES):
                mean = scale * (1.234 + ni + 0.1 * ci + 0.01 * conv_i) * 10.0 ** (-4 - ci)
                entries[name] = {"mean": mean, "low": 0.9 * mean, "high": 1.1 * mean, "n": 3, "n_diverged": 0,
                                 "paper": mean / 1.5, "ratio": 1.5}
            table[conv][cond] = {"cell": list(cell), "controllers": entries,
                                 "ranking": ["pid", "fldb"], "paper_ranking": ["pid", "fldb"],
                                 "ranking_matches": True, "best_matches": True}
    return {"command": "reproduce", "seeds": [0, 1, 2], "table": table, "map": None,
            "interval": "95 % Student-t interval of the mean over seeds", "versions": {"graspsim": "0"}}


def _layout(tmp_path, results: dict) -> tuple:
    docs = tmp_path / "docs"
    rep = docs / "results" / "reproduce"
    rep.mkdir(parents=True)
    (rep / "results.json").write_text(json.dumps(results))
    (rep / "command.txt").write_text("graspsim reproduce --seeds 3\n")
    cc = docs / "results" / "crosscheck"
    cc.mkdir(parents=True)
    (cc / "results.json").write_text(json.dumps({
        "tissue": {"model": "exponential"}, "input_noise": 5.0, "output_noise": 5.0, "seed": 0,
        "tolerance": {"position_m": 1e-9, "velocity_m_s": 1e-8},
        "rows": [{"controller": "fldb", "position": 6.939e-18, "velocity": 1.388e-16, "applied_force": 7.461e-14,
                  "cost_rel": 0.0, "ok": True}]}))
    (docs / "bench.json").write_text(
        json.dumps({"quick": False, "ode_run_s": {"pid": 0.02683}, "mpc_solve_ms": {"median": 1.539}})
    )
    readme = tmp_path / "README.md"
    readme.write_text(f"# x\n\n{docs_results.README_START}\nold\n{docs_results.README_END}\n\ntail\n")
    return docs, readme


def _numbers(text: str) -> list[float]:
    return [float(m) for m in re.findall(r"(?<![\w.])\d+\.\d+(?:e-?\d+)?(?![\w.])", text)]


def test_reproduce_table_carries_every_mean_of_the_file(tmp_path):
    results = _results()
    docs, readme = _layout(tmp_path, results)
    outputs = docs_results.generate(docs, readme)
    page = outputs[docs / "results" / "generated" / "reproduce_table.md"].decode()
    assert "graspsim reproduce --seeds 3" in page  # the command that made it
    rows = [line for line in page.splitlines() if line.startswith("| ") and "condition" not in line]
    assert len(rows) == len(CONDITIONS)
    for row, cond in zip(rows, CONDITIONS):
        cells = [c.strip() for c in row.strip("|").split("|")]
        for name, cell in zip(NAMES, cells[1:]):
            mean_text, ratio_text = cell.split(" (")
            want = results["table"]["measured"][cond]["controllers"][name]["mean"]
            assert float(mean_text) == float(f"{want:.2e}"), (cond, name, cell)
            assert float(ratio_text.rstrip(")")) == 1.5
    # the README gets the same table between its markers, and keeps the rest
    text = outputs[readme].decode()
    assert text.startswith("# x\n") and text.rstrip().endswith("tail") and "old" not in text
    assert rows[0] in text


def test_other_pages_carry_their_files_numbers(tmp_path):
    docs, readme = _layout(tmp_path, _results())
    outputs = docs_results.generate(docs, readme)
    cross = outputs[docs / "results" / "generated" / "crosscheck.md"].decode()
    assert {6.94e-18, 1.39e-16, 7.46e-14} <= set(_numbers(cross))
    bench = outputs[docs / "results" / "generated" / "bench.md"].decode()
    assert "`ode_run_s.pid` | 0.0268" in bench and "`mpc_solve_ms.median` | 1.54" in bench
    true_page = outputs[docs / "results" / "generated" / "reproduce_true.md"].decode()
    want = _results()["table"]["true"]["none"]["controllers"]["pid"]["mean"]
    assert float(f"{want:.2e}") in _numbers(true_page)


def test_check_finds_a_page_that_no_longer_matches_its_file(tmp_path):
    docs, readme = _layout(tmp_path, _results())
    docs_results.write(docs_results.generate(docs, readme))
    assert docs_results.check(docs_results.generate(docs, readme)) == []
    # new results: every page that shows them is stale until regenerated
    (docs / "results" / "reproduce" / "results.json").write_text(json.dumps(_results(scale=2.0)))
    stale = docs_results.check(docs_results.generate(docs, readme))
    assert docs / "results" / "generated" / "reproduce_table.md" in stale and readme in stale
    assert docs_results.main(["--docs", str(docs), "--readme", str(readme), "--check"]) == 1
    assert docs_results.main(["--docs", str(docs), "--readme", str(readme)]) == 0
    assert docs_results.main(["--docs", str(docs), "--readme", str(readme), "--check"]) == 0


def test_missing_results_render_as_a_note_not_as_numbers(tmp_path):
    docs = tmp_path / "docs"
    docs.mkdir()
    outputs = docs_results.generate(docs)
    page = outputs[docs / "results" / "generated" / "reproduce_table.md"].decode()
    assert "No results file" in page and _numbers(page) == []


def test_fmt():
    assert docs_results.fmt(6.2311e-4) == "6.23e-4"
    assert docs_results.fmt(0.02683) == "0.0268"
    assert docs_results.fmt(float("inf")) == "diverged"
    assert docs_results.fmt(None) == "–"


def test_robustness_page_carries_every_ratio_and_names_the_failing_cells():
    """A 2 x 2 map with one cell above the factor: the summary counts 3/4 and names that cell, its
    table cell is bold, and every ratio of the file is on the page to three decimals."""
    ratios = [{"alpha_scale": a, "beta_scale": b, "ratio": r}
              for (a, b), r in zip([(0.5, 0.5), (0.5, 2.0), (2.0, 0.5), (2.0, 2.0)], [1.012, 0.998, 1.2345, 1.05])]
    goal = {"cells": 4, "factor": 1.1, "failed_cells": [], "known": "mpc-adaptive@model=truth", "max_ratio": 1.2345,
            "median_ratio": 1.031, "nominal": None, "ratios": ratios, "twin": True, "within": 3,
            "worst_cell": [2.0, 0.5]}
    results = {"scales": {"alpha_scale": [0.5, 2.0], "beta_scale": [0.5, 2.0]},
               "noise": {"input_noise": 5.0, "output_noise": 5.0}, "seeds": list(range(10)),
               "sweep": {"n_runs": 80}, "config": {"version": "graspsim 0.1.0 src abc"},
               "learning_measured": {"mpc-adaptive": goal}}
    page = docs_results.robustness_page(results, "graspsim mismatch x", "r.json")
    assert "| `mpc-adaptive` | `mpc-adaptive@model=truth` | 3/4 within 10 % | 1.031 | 1.234 (2, 0.5) |" in page
    assert "(2, 0.5) 1.234 |" in page  # the failing cell, named
    assert "| 2 | **1.234** | 1.050 |" in page
    for r in ratios:
        assert f"{r['ratio']:.3f}" in page


def test_robustness_page_rounds_a_log_spaced_axis_to_three_digits():
    """A log-spaced axis (0.1 to 10 in 7 points gives 0.1, 0.215443469..., 0.464158883...) reads
    to three significant digits in the headers, the row labels, the worst cell and the failing
    cells, never as the float's seven."""
    taus, rel = [0.1, 0.2154434690031884, 0.46415888336127786], [0.0, 0.13333333333333333]
    ratios = [{"relaxation": r, "tau_scale": t, "ratio": 1.0 + 0.2 * (t == taus[2] and r == rel[1])}
              for t in taus for r in rel]
    goal = {"cells": 6, "factor": 1.1, "failed_cells": [], "known": "twin", "max_ratio": 1.2,
            "median_ratio": 1.0, "nominal": None, "ratios": ratios, "twin": True, "within": 5,
            "worst_cell": [rel[1], taus[2]]}
    results = {"scales": {"tau_scale": taus, "relaxation": rel}, "noise": {"input_noise": 5.0, "output_noise": 5.0},
               "seeds": [0], "sweep": {"n_runs": 6}, "learning_measured": {"learner": goal}}
    page = docs_results.robustness_page(results, "graspsim mismatch x", "r.json")
    assert "0.215" in page and "0.464" in page and "0.133" in page
    assert "0.2154" not in page and "0.4641" not in page and "0.1333" not in page
    assert "(0.133, 0.464) 1.200" in page or "(0.464, 0.133) 1.200" in page  # the failing cell, rounded


def test_robustness_page_lists_every_controllers_failed_runs_and_cpu_time():
    """With ``cpu_per_run`` and ``not_ok`` in the file, the page has a row per controller: its runs
    that did not end ok, counted by status, and its CPU seconds per run; a controller that only
    failed still has its row."""
    goal = {"cells": 1, "factor": 1.1, "failed_cells": [], "known": "mpc-robust@model=truth", "max_ratio": 1.0,
            "median_ratio": 1.0, "nominal": "mpc", "ratios": [{"alpha_scale": 1.0, "beta_scale": 1.0, "ratio": 1.0}],
            "twin": True, "within": 1, "worst_cell": [1.0, 1.0]}
    bad = [{"controller": "mpc", "status": "diverged"}, {"controller": "mpc", "status": "diverged"},
           {"controller": "mpc", "status": "solver_error"}, {"controller": "pid", "status": "diverged"}]
    results = {"scales": {"alpha_scale": [1.0], "beta_scale": [1.0]},
               "noise": {"input_noise": 5.0, "output_noise": 5.0}, "seeds": [0], "sweep": {"n_runs": 4},
               "learning_measured": {"mpc-robust": goal}, "not_ok": bad,
               "cpu_per_run": {"mpc-robust": {"median": 1.234, "mean": 2.5, "max": 7.75, "runs": 1},
                               "mpc": {"median": 0.25, "mean": 0.3, "max": 1.0, "runs": 3}}}
    page = docs_results.robustness_page(results, "graspsim mismatch x", "r.json", about=docs_results.TREE_RATIO)
    assert "| `mpc-robust` | none | 1.23 | 2.5 | 7.75 |" in page
    assert "| `mpc` | 2 diverged, 1 solver error | 0.25 | 0.3 | 1 |" in page
    assert "| `pid` | 1 diverged | – | – | – |" in page
    assert docs_results.TREE_RATIO in page


def test_twins_page_pairs_each_learner_with_its_twin_seed_by_seed():
    """Two learner/twin pairs on one cell: the means, the ratio, the seeds the learner wins and the
    one-sided paired t-test's p, here recomputed from the t statistic by hand (mean difference over
    its standard error, n - 1 degrees of freedom) so the page's use of scipy is checked too."""
    import math

    from scipy import stats

    jl = {"a": [1.0, 1.2, 0.9, 1.1], "b": [2.0, 2.1, 1.9, 2.3]}
    jt = {"a": [1.1, 1.3, 1.0, 1.0], "b": [2.0, 2.0, 2.0, 2.0]}
    rows = [{"controller": name + tw, "seed": str(s), "J_measured": repr(j)}
            for name in jl for tw, js in (("", jl[name]), ("@model=truth", jt[name])) for s, j in enumerate(js)]
    goal = {n: {"known": n + "@model=truth"} for n in (*jl, "c")}  # "c": no runs yet
    results = {"scales": {"tau_scale": [2.15443469], "relaxation": [0.8]},
               "noise": {"input_noise": 5.0, "output_noise": 5.0}, "seeds": [0, 1, 2, 3],
               "config": {"version": "graspsim 0.1.0 src abc"}, "learning_measured": goal}
    page = docs_results.twins_page(results, rows, "graspsim mismatch x", "h.json")
    assert "tau scale 2.15443, relaxation 0.8" in page and "4 paired seeds" in page
    for name in jl:
        d = [a - b for a, b in zip(jl[name], jt[name])]
        n = len(d)
        mean = sum(d) / n
        se = math.sqrt(sum((x - mean) ** 2 for x in d) / (n - 1) / n)
        p = stats.t.cdf(mean / se, n - 1)
        ml, mt = sum(jl[name]) / n, sum(jt[name]) / n
        wins = sum(x < 0 for x in d)
        row = (f"| `{name}` | `{name}@model=truth` | {docs_results.fmt(ml, 4, sci=True)} | "
               f"{docs_results.fmt(mt, 4, sci=True)} | {ml / mt:.3f} | {wins}/{n} | {docs_results.fmt(p)} |")
        assert row in page, (row, page)
    assert "| `c` | `c@model=truth` | – | – | – | 0/0 | – |" in page
    assert "No results file" in docs_results.twins_page(None, [], "c", "h.json")


def _identify_study(walk: float, anees: float) -> dict:
    """A tiny ``graspsim identify --prior-draws`` results.json: one noise level, two seeds, made-up figures."""
    block = {"mean_anees": anees, "inside": 0.5, "above": 0.25, "below": 0.25, "dimension": 4, "band": [3.0, 5.0]}
    runs = [{"covered_2sigma": {"alpha": 0.9, "beta": 0.8}}, {"covered_2sigma": {"alpha": 1.0, "beta": 0.6}}]
    return {"config": {"seeds": [0, 1], "tolerance": 0.05, "version": "graspsim 0 src x",
                       "estimator_settings": {"walk_std": [walk, walk, walk]}},
            "levels": [{"noise_pct": 5.0, "runs": runs, "converged": 1, "median_convergence_s": None,
                        "final_error": {"alpha": {"bias": 0.0123, "standard_error": 0.0045},
                                        "beta": {"bias": -0.0067, "standard_error": 0.0021}},
                        "nees": {"state": dict(block, mean_anees=2.81), "parameters": dict(block, mean_anees=1.44),
                                 "joint": block}}]}


def test_calibration_page_has_each_walks_figures_and_marks_the_default():
    studies = [("walk-0.001.json", _identify_study(0.001, 3.21)), ("walk-0.003.json", _identify_study(0.003, 4.22))]
    text = docs_results.calibration_page(studies, "bash scripts/docs_produce.sh calibration", "x", (0.003,) * 3)
    rows = [r for r in text.splitlines() if r.startswith("| 0.00")]
    assert len(rows) == 2
    assert rows[0].startswith("| 0.001 | 5 | 2.81 (50 %) | 1.44 (50 %) | 3.21 (50 %) |")
    assert rows[1].startswith("| 0.003 (default) | 5 |") and "4.22 (50 %)" in rows[1]
    # the coverage is the mean over the seeds, the bias in % with its standard error
    assert "| 0.95 / 0.70 | 1/2 | never (not every seed) | +1.23 % ± 0.45 / -0.67 % ± 0.21 |" in rows[0]
    assert "graspsim 0 src x" in text
    assert "No results file" in docs_results.calibration_page([], "cmd", "x", (0.003,) * 3)


def _card(version: str, controllers: list[str], quick: bool = False) -> dict:
    """A scorecard with one task: each controller's geometric-mean J/best and its coverage."""
    per = {c: {"geomean_ratio": 1.0 + 0.125 * i, "coverage": 3 - i % 3, "cells": 4} for i, c in enumerate(controllers)}
    return {"version": version, "quick": quick, "backend": "ode", "controllers": controllers,
            "tasks": [{"task": "grasp-liver", "per_controller": per}]}


def test_learning_page_names_the_source_of_the_sb3_table_when_it_differs(tmp_path):
    policy = "policy@path=docs/results/learning/policy-500.json"
    (tmp_path / "policy-500.json").write_text("{}")
    (tmp_path / "learning_curve-500.csv").write_text("rollouts,geomean_J\n0,0.5\n504,0.25\n")
    (tmp_path / "scorecard.json").write_text(json.dumps(_card("graspsim 0 src new", ["fldb", "mpc-adaptive", policy])))
    agent = "policy@function=sb3_policy:act"
    (tmp_path / "sb3_scorecard.json").write_text(json.dumps(_card("graspsim 0 src old", ["mpc-adaptive", agent], True)))
    text = docs_results.learning_page(tmp_path, "cmd", "x")
    assert "measured by graspsim 0 src new" in text and "measured by graspsim 0 src old" in text
    assert "another source than the table above" in text
    assert "| grasp-liver | 1 (3/4) | 1.12 (2/4) | 1.25 (1/4) |" in text  # the main table, from its card
    assert "| grasp-liver | 1 (3/4) | 1.12 (2/4) |" in text.split("sb3")[-1]  # the sb3 table, from its own
    # measured by the same source: no warning
    (tmp_path / "sb3_scorecard.json").write_text(json.dumps(_card("graspsim 0 src new", ["mpc-adaptive", agent], True)))
    assert "another source" not in docs_results.learning_page(tmp_path, "cmd", "x")
