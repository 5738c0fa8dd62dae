"""The MPC study of Sec. V-E: J against the prediction horizon t_p and the applied horizon t_a.

The paper says that enlarging t_p brings MPC towards the optimal open loop,
and that shrinking t_a (re-planning more often) strengthens the feedback and
so the resistance to noise, at the price of more computation. This sweeps
``graspsim.controllers.make("mpc", prediction_horizon=t_p, applied_horizon=t_a)`` over a
grid of (t_p, t_a) under each noise condition, N seeds each, with the optimal
open loop (``olopt``) as the reference, and records the solve wall times MPC
reports (``info()["solves"]``) as the price.
"""

from __future__ import annotations

import math
import statistics
from typing import Any, Mapping, Sequence

from graspsim.experiments import stats
from graspsim.experiments.specs import ControllerSpec
from graspsim.experiments.store import cost_field


def mpc_label(tp: float, ta: float) -> str:
    return f"mpc_tp{tp:g}_ta{ta:g}"


def specs(prediction_horizons: Sequence[float], applied_horizons: Sequence[float],
          *, reference: str | ControllerSpec | None = "olopt",
          options: Mapping[str, Any] | None = None) -> tuple[list[ControllerSpec], list[tuple[float, float]]]:
    """MPC specs for every (t_p, t_a) with t_a <= t_p, plus the reference spec (a name or a spec).

    ``options`` are MPC options every point shares (``--set``, ``[controller.mpc]``); they may not
    hold the two horizons the study sweeps.
    """
    base = dict(options or {})
    out, pairs = [], []
    for tp in prediction_horizons:
        for ta in applied_horizons:
            if ta <= tp * (1 + 1e-12):
                out.append(ControllerSpec.of("mpc", label=mpc_label(tp, ta), **{
                    **base, "prediction_horizon": float(tp), "applied_horizon": float(ta)}))
                pairs.append((float(tp), float(ta)))
    if reference:
        out.append(reference if isinstance(reference, ControllerSpec) else ControllerSpec(reference))
    return out, pairs


def summarize(rows: Sequence[dict], pairs: Sequence[tuple[float, float]], conditions: dict[str, tuple[float, float]],
              *, convention: str = "measured", reference: str | None = "olopt") -> dict[str, Any]:
    """Points (condition, t_p, t_a) -> mean J, interval, solve times; reference costs; the two claims."""
    col = cost_field(convention)
    points = []
    refs: dict[str, dict[str, float]] = {}
    for cond, cell in conditions.items():
        def at(label):
            return [r for r in rows if r["controller"] == label and (r["input_noise"], r["output_noise"]) == cell]

        for tp, ta in pairs:
            rs = at(mpc_label(tp, ta))
            iv = stats.mean_interval([r[col] for r in rs])
            med = [r["solve_median_s"] for r in rs if r.get("solve_median_s") is not None]
            mx = [r["solve_max_s"] for r in rs if r.get("solve_max_s") is not None]
            ns = [r["n_solves"] for r in rs if r.get("n_solves") is not None]
            points.append({
                "condition": cond, "prediction_horizon": tp, "applied_horizon": ta, **iv.as_dict(),
                "costs_by_seed": {int(r["seed"]): r[col] for r in rs},
                "solve_median_s": statistics.median(med) if med else None,
                "solve_max_s": max(mx) if mx else None,
                "solves_per_run": statistics.mean(ns) if ns else None,
                "wall_time_per_run_s": statistics.mean([r["wall_time_s"] for r in rs]) if rs else None,
            })
        if reference:
            rr = at(reference)
            if rr:
                refs[cond] = {reference: stats.mean_interval([r[col] for r in rr]).mean}
    return {"points": points, "reference": refs, "claims": claims(points, refs, conditions, reference)}


def claims(points, refs, conditions, reference="olopt") -> dict[str, Any]:
    """Check the two claims of Sec. V-E on the grid.

    * ``larger_tp_approaches_open_loop``: without noise, for every t_a, |J_mpc - J_olopt|
      does not grow as t_p grows (checked on consecutive t_p values).
    * ``smaller_ta_resists_noise``: under each noisy condition and every t_p with two
      or more t_a values, the smallest t_a has a lower mean J than the largest; the
      fraction of such (condition, t_p) pairs, and a Wilcoxon test on common seeds.
    """
    out: dict[str, Any] = {}
    quiet = [c for c, cell in conditions.items() if cell == (0.0, 0.0)]
    if quiet and reference and quiet[0] in refs:
        c0 = quiet[0]
        j_ol = refs[c0][reference]
        checks = []
        for ta in sorted({p["applied_horizon"] for p in points}):
            row = sorted((p for p in points if p["condition"] == c0 and p["applied_horizon"] == ta),
                         key=lambda p: p["prediction_horizon"])
            gaps = [abs(p["mean"] - j_ol) for p in row]
            if len(gaps) >= 2:
                checks.append({"applied_horizon": ta, "prediction_horizons": [p["prediction_horizon"] for p in row],
                               "gap_to_open_loop": gaps,
                               "monotone": all(b <= a for a, b in zip(gaps, gaps[1:]))})
        out["larger_tp_approaches_open_loop"] = {
            "holds": all(c["monotone"] for c in checks) if checks else None, "evidence": checks}
    else:
        out["larger_tp_approaches_open_loop"] = {"holds": None, "note": "needs the no-noise condition and olopt"}
    checks = []
    for cond, cell in conditions.items():
        if cell == (0.0, 0.0):
            continue
        for tp in sorted({p["prediction_horizon"] for p in points}):
            row = sorted((p for p in points if p["condition"] == cond and p["prediction_horizon"] == tp),
                         key=lambda p: p["applied_horizon"])
            if len(row) < 2:
                continue
            small, large = row[0], row[-1]
            seeds = sorted(set(small["costs_by_seed"]) & set(large["costs_by_seed"]))
            t = stats.paired_test([small["costs_by_seed"][s] for s in seeds],
                                  [large["costs_by_seed"][s] for s in seeds])
            checks.append({"condition": cond, "prediction_horizon": tp,
                           "applied_horizons": [p["applied_horizon"] for p in row],
                           "means": [p["mean"] for p in row],
                           "smallest_ta_better": bool(small["mean"] < large["mean"]),
                           "p_value": t.p_value, "significant": t.significant})
    frac = sum(c["smallest_ta_better"] for c in checks) / len(checks) if checks else math.nan
    out["smaller_ta_resists_noise"] = {"holds": bool(frac > 0.5) if checks else None, "fraction": frac,
                                       "evidence": checks}
    return out
