"""The scorecard: per task and cell, each controller against the best of those benchmarked together.

Per cell, for each controller, from the runs' J (Eq. 4, the scenario's cost convention):

* ``ratio``: its mean J over the lowest mean J of the cell (1 for the best; inf if it diverged or
  failed on some run: a mean over a diverged run is inf, never averaged away);
* ``best_or_within``: it is the cell's best, or within 10 % of it by the one-sided paired
  Wilcoxon test of ``graspsim map`` (:func:`graspsim.experiments.stats.near_test`, alpha 0.05;
  with 5 seeds the smallest p is 2^-5 = 0.031);
* ``win``: it is the cell's best by mean J; ``diverged`` and ``failed``: its runs that diverged,
  and that failed by its own fault (raised, NaN, wrong shape, over the time limit);
* the safety figures over its finished runs: the peak tissue force [N] (mean and max), its
  overshoot over the hold force (mean of max(0, peak - hold)), the time above the damage
  threshold [s] (mean);
* ``cpu_s``: the median CPU time of a run [s] (the median: a process's first run also compiles
  the loop).

Per task, for each controller: ``coverage`` (cells best or within), the geometric mean of the
ratio over the cells, the worst cell, the cells won, the runs diverged and failed, the largest
peak force, the mean overshoot and time above the threshold, and the median CPU time per run.
"""

from __future__ import annotations

import math
from typing import Any, Sequence

import numpy as np

from graspsim.experiments import noisemap
from graspsim.experiments.runs import FAILURES, STATUS_DIVERGED, STATUS_OK
from graspsim.experiments.store import cost_field

NEAR_FACTOR = noisemap.NEAR_FACTOR


def _mean(values: Sequence[float]) -> float:
    return float(np.mean(values)) if len(values) else math.nan


def _median(values: Sequence[float]) -> float:
    return float(np.median(values)) if len(values) else math.nan


def _cell_controller(rows: Sequence[dict], hold_force: float) -> dict[str, Any]:
    ok = [r for r in rows if r["status"] == STATUS_OK]
    peaks = [float(r["peak_force_N"]) for r in ok if r.get("peak_force_N") is not None]
    cpu = [float(r["cpu_time_s"]) for r in rows if r.get("cpu_time_s") is not None]
    return {
        "runs": len(rows),
        "diverged": sum(r["status"] == STATUS_DIVERGED for r in rows),
        "failed": sum(r["status"] in FAILURES for r in rows),
        "failures": sorted({f"{r['status']}: {r['message']}" for r in rows if r["status"] in FAILURES})[:3],
        "peak_force_mean_N": _mean(peaks),
        "peak_force_max_N": max(peaks) if peaks else math.nan,
        "overshoot_mean_N": _mean([max(0.0, p - hold_force) for p in peaks]),
        "time_above_mean_s": _mean([float(r["time_above_s"]) for r in ok if r.get("time_above_s") is not None]),
        "cpu_s": float(np.median(cpu)) if cpu else math.nan,
    }


def score_cell(per_rows: dict[str, list[dict]], controllers: Sequence[str], *, pairing: str, hold_force: float,
               convention: str = "measured") -> dict[str, Any]:
    """One cell: ``per_rows[controller]`` are its runs (with ``unit`` for ``pairing="unit"``)."""
    col = cost_field(convention)
    per: dict[str, dict[int, float]] = {}
    for c in controllers:
        rows = per_rows.get(c, [])
        if pairing == "unit":
            by: dict[int, list[float]] = {}
            for r in rows:
                by.setdefault(int(r["unit"]), []).append(float(r[col]))
            per[c] = {u: float(np.mean(v)) for u, v in by.items()}
        else:
            per[c] = {int(r["seed"]): float(r[col]) for r in rows}
    stats = noisemap.cell_statistics(per, controllers)
    finite = [m for m in stats["mean"].values() if math.isfinite(m)]
    best = min(finite) if finite else math.nan
    out: dict[str, Any] = {"n_paired": stats["n_seeds"], "winner": stats["winner"], "controllers": {}}
    for c in controllers:
        m = stats["mean"][c]
        ratio = math.inf if math.isinf(m) else (m / best if best > 0 else math.nan)
        near = stats.get("near_best", {}).get(c, {})
        entry = {
            "mean_J": m,
            "ratio": ratio,
            "win": stats["winner"] == c and math.isfinite(m),
            "best_or_within": bool(math.isfinite(m) and (stats["winner"] == c or near.get("significant", False))),
            "p_within": near.get("p_value", math.nan),
            **_cell_controller(per_rows.get(c, []), hold_force),
        }
        out["controllers"][c] = entry
    return out


def _geomean(values: Sequence[float]) -> float:
    if not values:
        return math.nan
    if any(math.isinf(v) for v in values):
        return math.inf
    if any(not (v > 0) for v in values):
        return math.nan
    return float(math.exp(sum(math.log(v) for v in values) / len(values)))


def summarize_task(cells: Sequence[dict], controllers: Sequence[str]) -> dict[str, dict[str, Any]]:
    """Per controller: coverage, geometric-mean ratio, worst cell, wins, divergences, failures."""
    out = {}
    for c in controllers:
        entries = [(cell["cell"], cell["controllers"][c]) for cell in cells]
        ratios = [e["ratio"] for _, e in entries]
        worst_cell, worst = max(entries, key=lambda ce: ce[1]["ratio"] if not math.isnan(ce[1]["ratio"]) else -1.0)
        out[c] = {
            "cells": len(entries),
            "coverage": sum(e["best_or_within"] for _, e in entries),
            "geomean_ratio": _geomean(ratios),
            "worst_ratio": worst["ratio"],
            "worst_cell": worst_cell,
            "wins": sum(e["win"] for _, e in entries),
            "diverged": sum(e["diverged"] for _, e in entries),
            "failed": sum(e["failed"] for _, e in entries),
            "failures": sorted({f for _, e in entries for f in e["failures"]})[:3],
            "peak_force_max_N": max((e["peak_force_max_N"] for _, e in entries
                                     if not math.isnan(e["peak_force_max_N"])), default=math.nan),
            "overshoot_mean_N": _mean([e["overshoot_mean_N"] for _, e in entries
                                       if not math.isnan(e["overshoot_mean_N"])]),
            "time_above_mean_s": _mean([e["time_above_mean_s"] for _, e in entries
                                        if not math.isnan(e["time_above_mean_s"])]),
            "cpu_s": _median([e["cpu_s"] for _, e in entries if not math.isnan(e["cpu_s"])]),
        }
    return out


def score_task(task, units, tables: Sequence[list[dict]], controllers: Sequence[str], *,
               damage_threshold: float, quick: bool = False) -> dict[str, Any]:
    """The scorecard of one task from its units and each unit's rows (in the units' order)."""
    hold = units[0].plan.scenario.reference_spec.hold_force_fraction * units[0].plan.scenario.tissue.peak_force
    convention = units[0].plan.scenario.conventions.cost_state
    groups: list[tuple[dict, dict[str, list[dict]]]] = []
    if task.pairing == "unit":
        pooled: dict[str, list[dict]] = {}
        for i, rows in enumerate(tables):
            for r in rows:
                pooled.setdefault(r["controller"], []).append(dict(r, unit=i))
        groups.append(({"population": len(units)}, pooled))
    else:
        for u, rows in zip(units, tables):
            per: dict[str, list[dict]] = {}
            for r in rows:
                per.setdefault(r["controller"], []).append(r)
            groups.append((dict(u.cell), per))
    cells = []
    for cell, per in groups:
        cells.append({"cell": cell, **score_cell(per, controllers, pairing=task.pairing, hold_force=hold,
                                                 convention=convention)})
    return {
        "task": task.name,
        "version": task.version,
        "summary": task.summary,
        "size": task.size_text(quick),
        "quick": quick,
        "pairing": task.pairing,
        "hold_force_N": hold,
        "damage_threshold_N": damage_threshold,
        "cost_convention": convention,
        "n_runs": sum(len(t) for t in tables),
        "cells": cells,
        "per_controller": summarize_task(cells, controllers),
    }
