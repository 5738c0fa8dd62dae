"""The noise-plane map of Fig. 6, with statistics over seeds and a check of the paper's claims.

The paper drew one trial per cell of the (input noise, output noise) plane and
admits outliers (Sec. V-E). Here each cell has N seeds, common to every
controller (the same noise realisation, scaled, for all: see
:mod:`graspsim.noise`), and gives:

* each controller's mean J with its 95 % t-interval (:func:`stats.mean_interval`);
* the probability that each controller wins: the fraction of seeds on which it
  has the lowest J (:func:`stats.win_fractions`);
* the winner, the controller with the lowest mean J, and whether it is
  significant: :data:`stats.PAIRED_TEST` against the runner-up at alpha = 0.05.

:func:`paper_claims` checks the four claims of Sec. V-E on the map.
"""

from __future__ import annotations

import math
from typing import Any, Sequence

import numpy as np

from graspsim.experiments import stats
from graspsim.experiments.store import cost_field

NEAR_FACTOR = 1.1
"""A controller "within 10 % of the best" has mean J <= 1.1 x the cell's best."""
OPEN_LOOP = "olopt"
FEEDBACK_LINEARIZATION = "fldb"
MPC = "mpc"


def cells_of(inputs: Sequence[float], outputs: Sequence[float]) -> tuple[tuple[float, float], ...]:
    """Every (input %, output %) pair, input-major."""
    return tuple((float(i), float(o)) for i in inputs for o in outputs)


def summarize(rows: Sequence[dict], controllers: Sequence[str], cells: Sequence[tuple[float, float]],
              *, convention: str = "measured") -> list[dict[str, Any]]:
    """Per cell: mean J and interval per controller, win probabilities, winner and its test."""
    col = cost_field(convention)
    by: dict[tuple, dict[int, float]] = {}
    for r in rows:
        by.setdefault((r["controller"], float(r["input_noise"]), float(r["output_noise"])), {})[int(r["seed"])] = r[col]
    out = []
    for cell in cells:
        per = {c: by.get((c, cell[0], cell[1]), {}) for c in controllers}
        out.append({"input_noise": cell[0], "output_noise": cell[1], **cell_statistics(per, controllers)})
    return out


def cell_statistics(per: dict[str, dict[int, float]], controllers: Sequence[str]) -> dict[str, Any]:
    """One cell of a map from ``per[controller][seed] = J``: on the seeds common to every
    controller, each one's mean J and interval, the win probabilities, the ranking, and the
    winner's paired test against the runner-up (shared by ``graspsim map`` and ``graspsim mismatch``)."""
    seeds = sorted(set.intersection(*(set(per.get(c, {})) for c in controllers))) if controllers else []
    costs = {c: [per[c][s] for s in seeds] for c in controllers}
    intervals = {c: stats.mean_interval(costs[c]) for c in controllers}
    means = {c: intervals[c].mean for c in controllers}
    order = stats.ranking(means)
    entry: dict[str, Any] = {
        "n_seeds": len(seeds),
        "mean": means,
        "interval": {c: intervals[c].as_dict() for c in controllers},
        "win_probability": stats.win_fractions(costs) if seeds else {c: math.nan for c in controllers},
        "ranking": order,
        "winner": order[0],
    }
    if seeds:
        entry["near_best"] = {c: stats.near_test(costs[c], costs[order[0]], factor=NEAR_FACTOR,
                                                 names=(c, order[0])).as_dict() for c in controllers}
    if len(order) > 1:
        t = stats.paired_test(costs[order[0]], costs[order[1]], names=(order[0], order[1]))
        entry.update(runner_up=order[1], p_value=t.p_value, significant=t.significant, n_paired=t.n)
    else:
        entry.update(runner_up=None, p_value=math.nan, significant=False, n_paired=0)
    return entry


def coverage(cells: list[dict], controllers: Sequence[str]) -> dict[str, dict[str, Any]]:
    """Per controller: in how many cells it is the best or within 10 % of the best (by mean J),
    in how many of those significantly (:func:`stats.near_test`), and the cells where it is not,
    worst first with their ratio to the best. ``everywhere`` is True when no cell is missed."""
    out: dict[str, dict[str, Any]] = {}
    for n in controllers:
        near = [c for c in cells if "near_best" in c]
        missed = [c for c in near if not c["near_best"][n]["within"]]
        weak = [c for c in near if c["near_best"][n]["within"] and not c["near_best"][n]["significant"]]
        out[n] = {
            "cells": len(near),
            "best": sum(c["winner"] == n for c in near),
            "within": len(near) - len(missed),
            "within_significant": sum(c["near_best"][n]["significant"] for c in near),
            "everywhere": not missed and bool(near),
            "missed": sorted(({"input_noise": c["input_noise"], "output_noise": c["output_noise"],
                               "best": c["winner"], "ratio": c["near_best"][n]["ratio"]} for c in missed),
                             key=lambda m: -m["ratio"]),
            "within_not_significant": [(c["input_noise"], c["output_noise"]) for c in weak],
        }
    return out


def _mean_angle(cells: list[dict], name: str, in_max: float, out_max: float) -> float | None:
    """Mean direction, in degrees, of the cells ``name`` wins: atan2(output / max output, input / max input).

    0 degrees is the input-noise axis (no output noise), 90 the output-noise axis
    (no input noise); the noise-free origin has no direction and is left out.
    """
    angles = [
        math.degrees(math.atan2(c["output_noise"] / (out_max or 1.0), c["input_noise"] / (in_max or 1.0)))
        for c in cells
        if c["winner"] == name and (c["input_noise"], c["output_noise"]) != (0.0, 0.0)
    ]
    return float(np.mean(angles)) if angles else None


def paper_claims(cells: list[dict], controllers: Sequence[str]) -> dict[str, dict[str, Any]]:
    """The four claims of Sec. V-E, each with its definition, verdict and evidence.

    A claim that needs a controller missing from the sweep is ``holds: None``.
    Winners are by mean J; ``significant_cells`` counts those whose winner
    passed the paired test.
    """
    have = set(controllers)
    ins = sorted({c["input_noise"] for c in cells})
    outs = sorted({c["output_noise"] for c in cells})
    wins = {n: sum(c["winner"] == n for c in cells) for n in controllers}
    sig = {n: sum(c["winner"] == n and c["significant"] for c in cells) for n in controllers}

    def need(*names):
        missing = [n for n in names if n not in have]
        return f"not evaluated: {', '.join(missing)} not in the sweep" if missing else None

    claims: dict[str, dict[str, Any]] = {}

    low = [c for c in cells if c["input_noise"] == ins[0]]
    why = need(OPEN_LOOP)
    frac = sum(c["winner"] == OPEN_LOOP for c in low) / len(low)
    claims["open_loop_best_at_low_input_noise"] = {
        "definition": f"olopt wins (lowest mean J) in more than half the cells at the lowest input noise "
                      f"({ins[0]:g} %)",
        "holds": None if why else bool(frac > 0.5),
        "evidence": {"fraction_won": frac, "cells": len(low),
                     "significant": sum(c["winner"] == OPEN_LOOP and c["significant"] for c in low)},
        **({"note": why} if why else {}),
    }

    hi_in = ins[0] + (ins[-1] - ins[0]) * 2 / 3
    lo_out = outs[0] + (outs[-1] - outs[0]) / 3
    region = [c for c in cells if c["input_noise"] >= hi_in and c["output_noise"] <= lo_out]
    why = need(FEEDBACK_LINEARIZATION)
    frac = sum(c["winner"] == FEEDBACK_LINEARIZATION for c in region) / len(region) if region else math.nan
    claims["fldb_best_at_high_input_low_output_noise"] = {
        "definition": f"fldb wins in more than half the cells with input >= {hi_in:g} % and output <= {lo_out:g} % "
                      "(upper third of the input range, lower third of the output range)",
        "holds": None if (why or not region) else bool(frac > 0.5),
        "evidence": {"fraction_won": frac, "cells": len(region),
                     "significant": sum(c["winner"] == FEEDBACK_LINEARIZATION and c["significant"] for c in region)},
        **({"note": why} if why else {}),
    }

    why = need(OPEN_LOOP, FEEDBACK_LINEARIZATION, MPC)
    ang = {n: _mean_angle(cells, n, ins[-1], outs[-1]) for n in (OPEN_LOOP, MPC, FEEDBACK_LINEARIZATION)}
    between = None
    if not why:
        a, m, b = ang[OPEN_LOOP], ang[MPC], ang[FEEDBACK_LINEARIZATION]
        between = bool(a is not None and m is not None and b is not None and min(a, b) < m < max(a, b))
    claims["mpc_in_between"] = {
        "definition": "in the (input, output) noise plane, axes scaled to the grid's maxima, the mean "
                      "direction atan2(output, input) of the cells MPC wins lies strictly between that of "
                      "the cells olopt wins (near the output axis, 90 deg) and that of the cells fldb wins "
                      "(near the input axis, 0 deg); the noise-free cell has no direction and is left out",
        "holds": between,
        "evidence": {"mean_direction_deg_of_won_cells": ang},
        **({"note": why} if why else {}),
    }

    why = need(MPC)
    best = max(wins.values()) if wins else 0
    claims["mpc_best_over_widest_range"] = {
        "definition": "MPC wins more cells than any other controller",
        "holds": None if why else bool(wins.get(MPC, 0) == best and sum(v == best for v in wins.values()) == 1),
        "evidence": {"cells_won": wins, "significant_cells_won": sig, "cells": len(cells)},
        **({"note": why} if why else {}),
    }
    return claims


def winner_grid(cells: list[dict], inputs: Sequence[float], outputs: Sequence[float], controllers: Sequence[str],
                axes: tuple[str, str] = ("input_noise", "output_noise")):
    """(winner index (n_out, n_in), significant (n_out, n_in) bool, log10 mean J per controller).

    ``axes`` names the cells' keys along x (``inputs``) and y (``outputs``)."""
    idx = {(c[axes[0]], c[axes[1]]): c for c in cells}
    win = np.zeros((len(outputs), len(inputs)), dtype=int)
    sig = np.zeros_like(win, dtype=bool)
    logj = {n: np.full((len(outputs), len(inputs)), np.nan) for n in controllers}
    for j, o in enumerate(outputs):
        for i, x in enumerate(inputs):
            c = idx[(float(x), float(o))]
            win[j, i] = list(controllers).index(c["winner"])
            sig[j, i] = c["significant"]
            for n in controllers:
                m = c["mean"][n]
                logj[n][j, i] = math.log10(m) if 0 < m < math.inf else np.nan
    return win, sig, logj
