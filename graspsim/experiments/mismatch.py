"""The robustness map: the best controller over the error of its tissue model.

The controllers model the tissue with one exponential law, the *belief*
(default: the paper's liver, m = 2 kg, d = 0.5 kg/s, alpha = 25 N, beta = 15 1/m).
Each cell of the map is a *truth*: the plant's tissue is the belief with

    alpha_true = s_alpha * alpha_model,   beta_true = s_beta * beta_model,

the scales log-spaced on each axis (``--alpha-scale 0.33:3:9``, :mod:`graspsim.experiments.grammar`). Mass and damping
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

The second form (``graspsim mismatch --tissue qlv``) puts viscoelastic truth under the
exponential model: the plant is Fung's QLV (:mod:`graspsim.tissues.qlv`) with the
elastic response of the plant's alpha, beta, and the controllers model exactly that
elastic response (the belief, by default the plant's alpha and beta: the exponential
law is right at t = 0+ and wrong by the relaxation after). The axes are

    tau_i = s_tau * tau_i(plant),     sum_i g_i = R,   g_i = R g_i(plant) / sum_j g_j(plant),

s_tau log-spaced (``--tau-scale 0.1:10:7``), the relaxation fraction R linear in [0, 1)
(``--relaxation 0:0.8:7``), the terms keeping the plant record's proportions (the
defaults 0.3 : 0.2). R = 0 is the exponential law itself (g_inf = 1: the same J as the
exponential plant, ``tests/test_mismatch.py``).

The hold reference on a relaxing plant: the task belongs to the truth, and the truth's
reference is the one of its *instantaneous* (elastic) response F_e = alpha (exp(beta p) - 1)
(:attr:`graspsim.presets.Scenario.reference`): x_r holds where F_e is half the peak force,
and u_r of the evaluated J is Eq. 5 with F_e. So every cell of a row has the same x_r and
u_r as the exponential plant: what changes from cell to cell is only the plant. On the
relaxed tissue a jaw held at x_r pushes less than u_r (g_inf F_e(x_r) after all terms
relax), so even an exact tracker pays a control term; that floor is the same for every
controller of a cell.
"""

from __future__ import annotations

import math
from dataclasses import replace
from typing import Any, Mapping, Sequence

import numpy as np

from graspsim.errors import ConfigError
from graspsim.experiments import noisemap
from graspsim.experiments.store import cost_field
from graspsim.params import TissueParams
from graspsim.presets import Scenario

AXES = ("alpha_scale", "beta_scale")
"""The keys of a cell along x and y."""

QLV_AXES = ("tau_scale", "relaxation")
"""The keys of a cell along x and y in the viscoelastic form (``--tissue qlv``)."""

FORMS = {"alpha_beta": AXES, "qlv": QLV_AXES}
"""The two forms of the map and their axes."""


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


def qlv_base(scenario: Scenario):
    """The plant's QLV record that the viscoelastic form scales; ConfigError if the plant is not QLV."""
    from graspsim.tissues.qlv import NAME, QLVParams

    rec = scenario.plant_tissue
    if not isinstance(rec, QLVParams):
        raise ConfigError("--tissue", getattr(rec, "model", "exponential"),
                          f"allowed: {NAME} for the --tau-scale/--relaxation map "
                          "(exponential: --alpha-scale/--beta-scale)")
    if math.fsum(rec.g) <= 0.0:
        raise ConfigError(f"tissue.{NAME}.g", list(rec.g),
                          "allowed: fractions with a positive sum (their proportions set the map's terms)")
    return rec


def qlv_truth_of(scenario: Scenario, tau_scale: float, relaxation: float):
    """The plant's QLV record of a cell: every tau_i times ``tau_scale``, the g_i rescaled to sum ``relaxation``."""
    base = qlv_base(scenario)
    total = math.fsum(base.g)
    return replace(base, g=tuple(relaxation * g / total for g in base.g),
                   tau=tuple(tau_scale * t for t in base.tau))


def qlv_cell_scenario(scenario: Scenario, tau_scale: float, relaxation: float) -> Scenario:
    """``scenario`` with the QLV plant of the cell; the jaw, alpha, beta, the task and the belief kept."""
    return replace(scenario, plant_tissue=qlv_truth_of(scenario, tau_scale, relaxation), model=scenario.belief)


CELL_SCENARIO = {"alpha_beta": cell_scenario, "qlv": qlv_cell_scenario}
"""Each form's scenario of a cell (x value, y value)."""


def plans(controllers, scenario: Scenario, alpha_scales, beta_scales, noise: tuple[float, float], seeds,
          *, backend: str = "ode", seeds_per_task: int | None = None,
          form: str = "alpha_beta") -> list[tuple[tuple[float, float], Any]]:
    """One :class:`SweepPlan` per cell: [((x, y), plan)], x-major.

    ``form="alpha_beta"``: x, y are the alpha and beta scales; ``form="qlv"``: the tau scale
    and the relaxation fraction (``alpha_scales`` and ``beta_scales`` hold those values).
    """
    from graspsim.experiments.plan import SweepPlan

    make_cell = CELL_SCENARIO[form]
    out = []
    for cell in cells_of(alpha_scales, beta_scales):
        out.append((cell, SweepPlan(
            controllers=tuple(controllers),
            scenario=make_cell(scenario, *cell),
            cells=(tuple(noise),),
            seeds=tuple(seeds),
            backend=backend,
            seeds_per_task=seeds_per_task,
        )))
    return out


def tag_rows(cell: tuple[float, float], rows: Sequence[dict], axes: tuple[str, str] = AXES) -> list[dict]:
    """The rows of a cell's plan with the cell's axis values."""
    return [dict(r, **{axes[0]: cell[0], axes[1]: cell[1]}) for r in rows]


def summarize(rows: Sequence[dict], controllers: Sequence[str], cells: Sequence[tuple[float, float]],
              *, convention: str = "measured", axes: tuple[str, str] = AXES) -> list[dict[str, Any]]:
    """Per cell: the statistics of ``graspsim map`` (:func:`noisemap.cell_statistics`) and its axis values."""
    col = cost_field(convention)
    ax, ay = axes
    by: dict[tuple, dict[int, float]] = {}
    for r in rows:
        by.setdefault((r["controller"], float(r[ax]), float(r[ay])), {})[int(r["seed"])] = r[col]
    out = []
    for cell in cells:
        per = {c: by.get((c, cell[0], cell[1]), {}) for c in controllers}
        out.append({ax: cell[0], ay: cell[1], **noisemap.cell_statistics(per, controllers)})
    return out


def nearest_known(cells: Sequence[dict], axes: tuple[str, str] = AXES) -> dict:
    """The cell nearest to no model error: both scales 1 in log distance; in the QLV form the
    smallest relaxation (0: the exponential law, whatever tau), tau scale nearest 1."""
    if tuple(axes) == QLV_AXES:
        return min(cells, key=lambda c: (c["relaxation"], abs(math.log(c["tau_scale"]))))
    return min(cells, key=lambda c: math.log(c[axes[0]]) ** 2 + math.log(c[axes[1]]) ** 2)


def cpu_per_run(rows: Sequence[dict], controllers: Sequence[str]) -> dict[str, dict[str, float]]:
    """Each controller's CPU seconds per run over the map (every run it started, ok or not):
    median, mean and max, and ``runs`` (how many had a time). A controller's CPU time includes
    what it builds for a cell (an NLP, a scenario tree) in the run that builds it."""
    out: dict[str, dict[str, float]] = {}
    for n in controllers:
        t = [float(r["cpu_time_s"]) for r in rows if r["controller"] == n and r.get("cpu_time_s") is not None]
        if t:
            out[n] = {"median": float(np.median(t)), "mean": float(np.mean(t)), "max": float(np.max(t)), "runs": len(t)}
    return out


def robustness(cells: Sequence[dict], controllers: Sequence[str], axes: tuple[str, str] = AXES) -> dict[str, Any]:
    """Numbers for the closing note: cells won, and each controller's mean J against its own
    at the known-model cell (:func:`nearest_known`): median and worst ratio, the worst cell,
    and the cells where it diverged on some seed."""
    ax, ay = axes
    known = nearest_known(cells, axes)
    wins = {n: sum(c["winner"] == n for c in cells) for n in controllers}
    sig = {n: sum(c["winner"] == n and c["significant"] for c in cells) for n in controllers}
    per: dict[str, Any] = {}
    for n in controllers:
        j0 = known["mean"][n]
        ratios = [(c["mean"][n] / j0 if j0 > 0 else math.nan, c) for c in cells]
        finite = [r for r, _ in ratios if math.isfinite(r)]
        diverged = [[c[ax], c[ay]] for c in cells if c["interval"][n]["n_diverged"]]
        worst_r, worst_c = max(ratios, key=lambda rc: rc[0] if not math.isnan(rc[0]) else -1.0)
        per[n] = {
            "known_model_J": j0,
            "median_ratio": float(np.median(finite)) if finite else math.nan,
            "max_ratio": worst_r,
            "worst_cell": [worst_c[ax], worst_c[ay]],
            "cells_diverged": diverged,
        }
    return {"axes": list(axes), "known_model_cell": [known[ax], known[ay]], "cells_won": wins,
            "significant_cells_won": sig, "cells": len(cells), "per_controller": per}


LEARNERS = ("-adaptive", "-robust")
"""Name suffixes of the controllers that learn or hedge the tissue: ``mpc-adaptive`` is of the ``mpc`` family."""


def family(name: str) -> str | None:
    """The controller family of a learning controller's label (``mpc-adaptive@applied_horizon=0.01`` -> ``mpc``),
    else None."""
    base = name.split("@")[0]
    fam = base
    while any(fam.endswith(sfx) for sfx in LEARNERS):  # mpc-robust-adaptive -> mpc
        fam = next(fam[: -len(sfx)] for sfx in LEARNERS if fam.endswith(sfx))
    return fam if fam != base else None


def shared_twins(specs: Sequence[Any]) -> dict[str, str]:
    """{learner label: label of a run twin} for each learner whose own ``X@model=truth`` is not
    run but whose twin is the same controller as one that is (built the same, with the same
    settings): ``mpc-adaptive`` and ``mpc-adaptive@ekf.relaxation_basis=[...]`` share theirs."""
    labels = {s.label for s in specs}
    run_twins = [(s, s.make()) for s in specs if s.knows_truth]
    out: dict[str, str] = {}
    for s in specs:
        if s.knows_truth or not family(s.label) or f"{s.label}@model=truth" in labels:
            continue
        own = replace(s, label="", model="truth").make()
        for t, built in run_twins:
            if type(built) is type(own) and _settings(built) == _settings(own):
                out[s.label] = t.label
                break
    return out


def _settings(controller) -> dict:
    return {k: v for k, v in controller.info().items() if k != "name"}


def learning_goal(cells: Sequence[dict], controllers: Sequence[str], axes: tuple[str, str] = AXES,
                  *, factor: float = noisemap.NEAR_FACTOR, twins: Mapping[str, str] | None = None) -> dict[str, Any]:
    """Per learning controller X of family F (:func:`family`) run beside its known-model twin
    ``X@model=truth`` (the learner with its learning off and the same information; else the
    twin it shares with another learner, ``twins`` from :func:`shared_twins`; else the
    family's ``F@model=truth``) and the nominal ``F``, if run, per cell, by mean J:

    * ``ratio`` = J(X) / J(known); the goal's first half: ratio <= ``factor`` (1.1: within 10 %);
    * where the nominal loses more than 10 % (J(F) / J(F@model=truth) > factor, or it diverged), the
      second half: J(X) < J(F).

    Returns {X: {known, nominal, cells, within, failed_cells, median_ratio, max_ratio, worst_cell,
    nominal_loses, beats_nominal, not_beaten_cells, ratios: [{axes..., ratio, nominal_ratio}]}}.
    """
    ax, ay = axes
    out: dict[str, Any] = {}
    for n in controllers:
        fam = family(n)
        if not fam or "@model=truth" in n:  # not a learner, or a known-model baseline (a twin)
            continue
        twin = f"{n}@model=truth"
        shared = (twins or {}).get(n)
        known = twin if twin in controllers else shared or f"{fam}@model=truth"
        if known not in controllers:
            continue
        nominal = fam if fam in controllers else None
        rows = []
        for c in cells:
            jk = c["mean"][known]
            row = {ax: c[ax], ay: c[ay], "ratio": c["mean"][n] / jk if jk > 0 else math.nan}
            if nominal:
                row["nominal_ratio"] = c["mean"][nominal] / jk if jk > 0 else math.nan
            rows.append(row)
        finite = [r["ratio"] for r in rows if math.isfinite(r["ratio"])]
        worst = max(rows, key=lambda r: r["ratio"] if not math.isnan(r["ratio"]) else -1.0)
        entry = {"known": known, "twin": known in (twin, shared), "nominal": nominal, "factor": factor,
                 "cells": len(rows),
                 "within": sum(r["ratio"] <= factor for r in rows),
                 "failed_cells": [[r[ax], r[ay]] for r in rows if not r["ratio"] <= factor],
                 "median_ratio": float(np.median(finite)) if finite else math.nan,
                 "max_ratio": worst["ratio"], "worst_cell": [worst[ax], worst[ay]], "ratios": rows}
        if nominal:
            losing = [r for r in rows if not r["nominal_ratio"] <= factor]
            entry["nominal_loses"] = len(losing)
            entry["beats_nominal"] = sum(r["ratio"] < r["nominal_ratio"] for r in losing)
            entry["not_beaten_cells"] = [[r[ax], r[ay]] for r in losing if not r["ratio"] < r["nominal_ratio"]]
        out[n] = entry
    return out
