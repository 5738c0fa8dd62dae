"""The robustness map (issue 9, Sec. 4): the best controller over the error of its tissue model.

The controllers model the tissue with one exponential law, the *belief*
(default: the paper's liver, m = 2 kg, d = 0.5 kg/s, alpha = 25 N, beta = 15 1/m).
Each cell of the map is a *truth*: the plant's tissue is the belief with

    alpha_true = s_alpha * alpha_model,   beta_true = s_beta * beta_model,

the scales log-spaced on each axis (``--alpha-scale 0.33:3:9``). Mass and damping
are the plant's (not scaled). The task belongs to the truth (:mod:`graspsim.presets`):
the hold at half the peak force is a position on the true tissue, so x_r, u_r of
the evaluated J, Eq. 25's rho and the noise scales change from cell to cell; the
controllers get the reference and the task's weights and plan on their belief.

Each cell is its own :class:`~graspsim.experiments.sweep.SweepPlan` (one scenario,
one noise level, N seeds); the plans run as one task graph in one store, so the
map resumes, runs on a pool or on Dask, and keys every run by its truth and
belief. Per cell the statistics are those of ``graspsim map``
(:func:`graspsim.experiments.noisemap.cell_statistics`): mean J with a 95 %
t-interval, win probabilities over the common seeds, and the Wilcoxon signed-rank
test of the winner against the runner-up.
"""

from __future__ import annotations

import math
from dataclasses import replace
from typing import Any, Sequence

import numpy as np

from graspsim.errors import ConfigError
from graspsim.experiments import noisemap
from graspsim.experiments.store import cost_field
from graspsim.params import TissueParams
from graspsim.presets import Scenario

AXES = ("alpha_scale", "beta_scale")
"""The keys of a cell along x and y."""


def parse_scales(text: str, field: str) -> tuple[float, ...]:
    """Scales (true over model, > 0): ``LO:HI:N`` log-spaced inclusive (0.33:3:9), ``a,b,c`` or one number."""
    text = str(text).strip()
    allowed = "allowed: LO:HI:N with 0 < LO <= HI and N >= 1 (log-spaced, e.g. 0.33:3:9), a comma list, or one number > 0"
    try:
        if ":" in text:
            parts = text.split(":")
            if len(parts) != 3:
                raise ValueError
            lo, hi, n = float(parts[0]), float(parts[1]), int(parts[2])
            if not (math.isfinite(lo) and math.isfinite(hi)) or lo <= 0 or hi < lo or n < 1 or (n == 1 and lo != hi):
                raise ValueError
            values = np.geomspace(lo, hi, n) if n > 1 else np.array([lo])
        else:
            values = np.array([float(p) for p in text.split(",") if p.strip()])
    except ValueError:
        raise ConfigError(field, text, allowed) from None
    if values.size == 0 or not np.all(np.isfinite(values)) or np.any(values <= 0):
        raise ConfigError(field, text, allowed)
    out = tuple(dict.fromkeys(float(f"{v:.9g}") for v in values))
    if len(out) != values.size:
        raise ConfigError(field, text, "allowed: distinct scales")
    return out


def cells_of(alpha_scales: Sequence[float], beta_scales: Sequence[float]) -> tuple[tuple[float, float], ...]:
    """Every (alpha scale, beta scale) pair, alpha-major."""
    return tuple((float(a), float(b)) for a in alpha_scales for b in beta_scales)


def truth_of(scenario: Scenario, alpha_scale: float, beta_scale: float) -> TissueParams:
    """The plant's tissue of a cell: ``scenario``'s, with alpha and beta the belief's times the scales."""
    model = scenario.belief
    return replace(scenario.tissue, alpha=model.alpha * alpha_scale, beta=model.beta * beta_scale)


def cell_scenario(scenario: Scenario, alpha_scale: float, beta_scale: float) -> Scenario:
    """``scenario`` with the truth of the cell and the controllers' model kept."""
    return replace(scenario, tissue=truth_of(scenario, alpha_scale, beta_scale), model=scenario.belief)


def plans(controllers, scenario: Scenario, alpha_scales, beta_scales, noise: tuple[float, float], seeds,
          *, backend: str = "ode", seeds_per_task: int | None = None) -> list[tuple[tuple[float, float], Any]]:
    """One :class:`SweepPlan` per cell: [((alpha scale, beta scale), plan)], alpha-major."""
    from graspsim.experiments.sweep import SweepPlan

    out = []
    for cell in cells_of(alpha_scales, beta_scales):
        out.append((cell, SweepPlan(
            controllers=tuple(controllers),
            scenario=cell_scenario(scenario, *cell),
            cells=(tuple(noise),),
            seeds=tuple(seeds),
            backend=backend,
            seeds_per_task=seeds_per_task,
        )))
    return out


def tag_rows(cell: tuple[float, float], rows: Sequence[dict]) -> list[dict]:
    """The rows of a cell's plan with the cell's scales."""
    return [dict(r, alpha_scale=cell[0], beta_scale=cell[1]) for r in rows]


def summarize(rows: Sequence[dict], controllers: Sequence[str], cells: Sequence[tuple[float, float]],
              *, convention: str = "measured") -> list[dict[str, Any]]:
    """Per cell: the statistics of ``graspsim map`` (:func:`noisemap.cell_statistics`) and its scales."""
    col = cost_field(convention)
    by: dict[tuple, dict[int, float]] = {}
    for r in rows:
        by.setdefault((r["controller"], float(r["alpha_scale"]), float(r["beta_scale"])), {})[int(r["seed"])] = r[col]
    out = []
    for cell in cells:
        per = {c: by.get((c, cell[0], cell[1]), {}) for c in controllers}
        out.append({"alpha_scale": cell[0], "beta_scale": cell[1], **noisemap.cell_statistics(per, controllers)})
    return out


def nearest_known(cells: Sequence[dict]) -> dict:
    """The cell nearest to no model error (both scales 1, in log distance)."""
    return min(cells, key=lambda c: math.log(c["alpha_scale"]) ** 2 + math.log(c["beta_scale"]) ** 2)


def robustness(cells: Sequence[dict], controllers: Sequence[str]) -> dict[str, Any]:
    """Numbers for the closing note: cells won, and each controller's mean J against its own
    at the known-model cell (scales 1, 1, or the nearest): median and worst ratio, the worst cell,
    and the cells where it diverged on some seed."""
    known = nearest_known(cells)
    wins = {n: sum(c["winner"] == n for c in cells) for n in controllers}
    sig = {n: sum(c["winner"] == n and c["significant"] for c in cells) for n in controllers}
    per: dict[str, Any] = {}
    for n in controllers:
        j0 = known["mean"][n]
        ratios = [(c["mean"][n] / j0 if j0 > 0 else math.nan, c) for c in cells]
        finite = [r for r, _ in ratios if math.isfinite(r)]
        diverged = [[c["alpha_scale"], c["beta_scale"]] for c in cells if c["interval"][n]["n_diverged"]]
        worst_r, worst_c = max(ratios, key=lambda rc: rc[0] if not math.isnan(rc[0]) else -1.0)
        per[n] = {
            "known_model_J": j0,
            "median_ratio": float(np.median(finite)) if finite else math.nan,
            "max_ratio": worst_r,
            "worst_cell": [worst_c["alpha_scale"], worst_c["beta_scale"]],
            "cells_diverged": diverged,
        }
    return {"known_model_cell": [known["alpha_scale"], known["beta_scale"]], "cells_won": wins,
            "significant_cells_won": sig, "cells": len(cells), "per_controller": per}
