"""The reproduction of Sec. V: four controllers under four noise conditions, beside the paper's numbers.

The paper's costs (Sec. V-A to V-D, and the captions of Figs. 3-5) are
:data:`PAPER_COSTS`, the one place they are written. Each condition runs N
seeds per controller (:mod:`graspsim.experiments.sweep`); the table gives the
mean J with a 95 % t-interval over seeds, the ratio to the paper's value, the
ranking per condition and whether it matches the paper's, under both state
conventions of the cost (``measured``: the position term on the measured
output, as the paper's numbers imply; ``true``: on the true state).

:func:`traces` re-runs one seed per controller and condition for Figs. 3-5 and
the rerun recording, keeping only decimated arrays (one rollout in memory at a
time).
"""

from __future__ import annotations

import math
from typing import Any, Callable, Mapping, Sequence

import numpy as np

from graspsim.experiments import stats
from graspsim.experiments.store import cost_field

CONDITIONS: dict[str, tuple[float, float]] = {
    "none": (0.0, 0.0),
    "input": (5.0, 0.0),
    "output": (0.0, 5.0),
    "both": (5.0, 5.0),
}
"""The paper's four conditions: (input noise %, output noise %) (Sec. V-A to V-D)."""

CONDITION_TITLES = {
    "none": "no noise (Sec. V-A)",
    "input": "5 % input noise (Sec. V-B, Fig. 3)",
    "output": "5 % output noise (Sec. V-C, Fig. 4)",
    "both": "5 % input and output noise (Sec. V-D, Fig. 5)",
}
FIGURE_NAMES = {"none": "fig_no_noise", "input": "fig3_input_noise", "output": "fig4_output_noise",
                "both": "fig5_input_output_noise"}

PAPER_COSTS: dict[str, dict[str, float]] = {
    "none": {"olopt": 6.931e-7, "mpc": 7.333e-7, "fldb": 9.145e-5, "pid": 5.850e-4},  # Sec. V-A
    "input": {"pid": 1.678e-3, "fldb": 3.769e-4, "olopt": 4.228e-3, "mpc": 1.033e-3},  # Sec. V-B, Fig. 3
    "output": {"pid": 2.910e-2, "fldb": 1.050e-2, "olopt": 2.686e-4, "mpc": 6.165e-4},  # Sec. V-C, Fig. 4
    "both": {"pid": 3.140e-2, "fldb": 1.080e-2, "olopt": 3.635e-3, "mpc": 1.334e-3},  # Sec. V-D, Fig. 5
}
"""J of Eq. 4 reported in Sec. V (one trial each), by condition and controller."""

PAPER_CONTROLLERS = ("pid", "fldb", "olopt", "mpc")


def condition_of(input_noise: float, output_noise: float) -> str | None:
    for name, cell in CONDITIONS.items():
        if cell == (float(input_noise), float(output_noise)):
            return name
    return None


def summarize(rows: Sequence[Mapping], controllers: Sequence[str]) -> dict[str, Any]:
    """The reproduction table under both conventions.

    Returns ``{convention: {condition: {"controllers": {name: {...}}, "ranking",
    "paper_ranking", "ranking_matches", "best_matches"}}}``; each controller entry
    has mean, low, high, n, n_diverged, paper, ratio (ours / paper's).
    """
    out: dict[str, Any] = {}
    for conv in ("measured", "true"):
        col = cost_field(conv)
        per_cond: dict[str, Any] = {}
        for cond, cell in CONDITIONS.items():
            entries = {}
            for name in controllers:
                vals = [r[col] for r in rows if r["controller"] == name
                        and (float(r["input_noise"]), float(r["output_noise"])) == cell]
                iv = stats.mean_interval(vals)
                paper = PAPER_COSTS[cond].get(name)
                entries[name] = {
                    **iv.as_dict(),
                    "paper": paper,
                    "ratio": (iv.mean / paper) if paper and math.isfinite(iv.mean) else (math.inf if paper else None),
                    "statuses": _count(r["status"] for r in rows if r["controller"] == name
                                       and (float(r["input_noise"]), float(r["output_noise"])) == cell),
                }
            means = {n: e["mean"] for n, e in entries.items()}
            ours = stats.ranking(means)
            in_paper = [n for n in controllers if n in PAPER_COSTS[cond]]
            paper_rank = stats.ranking({n: PAPER_COSTS[cond][n] for n in in_paper})
            ours_common = [n for n in ours if n in in_paper]
            per_cond[cond] = {
                "cell": list(cell),
                "controllers": entries,
                "ranking": ours,
                "paper_ranking": paper_rank,
                "ranking_matches": (ours_common == paper_rank) if len(paper_rank) > 1 else None,
                "best_matches": (ours_common[:1] == paper_rank[:1]) if paper_rank else None,
            }
        out[conv] = per_cond
    return out


def _count(items) -> dict[str, int]:
    d: dict[str, int] = {}
    for i in items:
        d[i] = d.get(i, 0) + 1
    return d


def format_table(summary: Mapping[str, Any], controllers: Sequence[str], n_seeds: int) -> str:
    """The table as text, one block per convention."""
    lines = []
    width = max([11, *(len(n) for n in controllers)])  # variant labels (mpc@applied_horizon=0.1) fit
    interval_note = ("95 % t-interval over seeds" if n_seeds > 1
                     else "one seed: no interval (run with --seeds N > 1 for one)")
    for conv, title in (("measured", "state term on the MEASURED output (the paper's numbers imply this)"),
                        ("true", "state term on the TRUE state")):
        lines.append(f"J of Eq. 4, {title}; mean of {n_seeds} seed(s), {interval_note}")
        lines.append(f"{'condition':<9} {'controller':<{width}} {'mean J':>10} {'95% interval':>25} "
                     f"{'paper':>10} {'ratio':>7}  notes")
        for cond, block in summary[conv].items():
            for name in controllers:
                e = block["controllers"][name]
                if n_seeds > 1 and math.isfinite(e["mean"]):
                    ivl = f"[{e['low']:.3e}, {e['high']:.3e}]"
                else:
                    ivl = "-"
                paper = f"{e['paper']:.3e}" if e["paper"] else "-"
                ratio = f"{e['ratio']:.2f}" if e["ratio"] is not None and math.isfinite(e["ratio"]) else "-"
                note = "" if e["n_diverged"] == 0 else f"{e['n_diverged']}/{e['n']} runs diverged or failed"
                mean = f"{e['mean']:.3e}" if math.isfinite(e["mean"]) else "inf"
                lines.append(f"{cond:<9} {name:<{width}} {mean:>10} {ivl:>25} {paper:>10} {ratio:>7}  {note}")
            m = block["ranking_matches"]
            verdict = {True: "matches", False: "DIFFERS", None: "n/a"}[m]
            lines.append(f"{'':<9} ranking ours: {' < '.join(block['ranking'])}; paper: "
                         f"{' < '.join(block['paper_ranking'])} -> {verdict}"
                         f" (best {'matches' if block['best_matches'] else 'differs'})")
        lines.append("")
    return "\n".join(lines)


def _decimate(a: np.ndarray, stride: int) -> np.ndarray:
    return np.ascontiguousarray(a[::stride])


def traces(
    specs,
    scenario,
    *,
    backend: str = "ode",
    plant_options: Mapping | None = None,
    seed: int = 0,
    conditions: Sequence[str] = tuple(CONDITIONS),
    max_points: int = 5000,
    on_rollout: Callable[[str, str, Any], None] | None = None,
) -> dict[str, Any]:
    """Re-run ``seed`` of each controller under each condition; decimated arrays for the figures.

    Args:
        on_rollout: called as ``on_rollout(condition, label, rollout)`` with each full
            rollout before it is dropped (e.g. to log it to a rerun recording).

    Returns:
        ``{"reference": {t, x1r, x2r, ur}, condition: {label: {t, x1, x2, u, J}}}``.
    """
    from graspsim.errors import SimulationDiverged, SolverError
    from graspsim.runner import run

    n = scenario.n_samples
    stride = max(1, n // max_points)
    t = np.arange(n + 1) * scenario.conventions.sample_period
    x1r, x2r, _ = scenario.reference.evaluate(t[::stride])
    out: dict[str, Any] = {"reference": {"t": t[::stride], "x1r": x1r, "x2r": x2r,
                                         "ur": scenario.reference.steady_input(t[::stride])}}
    for cond in conditions:
        cell = CONDITIONS[cond]
        sc = scenario.with_noise(cell[0], cell[1], seed)
        out[cond] = {}
        for spec in specs:
            try:
                r = run(spec.make(), sc, backend=backend, plant_options=dict(plant_options or {}))
            except (SimulationDiverged, SolverError):
                continue  # the table reports it; no trajectory to draw
            nu = r.u_applied.shape[0]
            out[cond][spec.label] = {
                "t": _decimate(r.t[:nu], stride), "x1": _decimate(r.x[:nu, 0], stride),
                "x2": _decimate(r.x[:nu, 1], stride), "u": _decimate(r.u_applied, stride),
                "J": {k: c.total for k, c in r.costs.items()},
            }
            if on_rollout is not None:
                on_rollout(cond, spec.label, r)
            del r
    return out
