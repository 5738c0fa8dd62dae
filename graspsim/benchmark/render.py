"""The scorecard for people: a Markdown table per task, a printed summary, and one PNG."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any, Sequence


def _num(v: float, fmt: str = ".3g") -> str:
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return "-"
    if isinstance(v, float) and math.isinf(v):
        return "inf"
    return format(v, fmt)


def _cell_text(cell: dict) -> str:
    if "population" in cell:
        return f"population of {cell['population']}"
    if "condition" in cell:
        return f"condition {cell['condition']}"
    return ", ".join(f"{k} {_num(float(v), 'g')}" for k, v in cell.items())


COLUMNS = ("controller", "coverage", "J/best (geomean)", "worst cell", "wins", "diverged", "failed",
           "peak F max [N]", "overshoot [N]", "t > threshold [s]", "CPU/run [s]")


def task_rows(task: dict, controllers: Sequence[str]) -> list[list[str]]:
    """One row of text per controller, best geometric-mean ratio first."""
    per = task["per_controller"]
    order = sorted(controllers, key=lambda c: (per[c]["geomean_ratio"] if not math.isnan(per[c]["geomean_ratio"])
                                               else math.inf, c))
    rows = []
    for c in order:
        e = per[c]
        rows.append([c, f"{e['coverage']}/{e['cells']}", _num(e["geomean_ratio"]),
                     f"{_num(e['worst_ratio'])} at {_cell_text(e['worst_cell'])}", str(e["wins"]), str(e["diverged"]),
                     str(e["failed"]), _num(e["peak_force_max_N"], ".1f"), _num(e["overshoot_mean_N"], ".2f"),
                     _num(e["time_above_mean_s"], ".3g"), _num(e["cpu_s"], ".2f")])
    return rows


def markdown(card: dict[str, Any]) -> str:
    """The scorecard as Markdown: one table per task (the per-task summary lines)."""
    controllers = card["controllers"]
    out = [f"# graspsim benchmark scorecard{' (quick)' if card['quick'] else ''}", "",
           f"{card['version']}; backend {card['backend']}; damage threshold {card['damage_threshold_N']:g} N. "
           "Coverage: cells where the controller is the best or within 10 % of it (one-sided paired "
           "Wilcoxon test, alpha 0.05). J/best: its mean J over the best mean J of the cell, geometric mean "
           "over the cells.", ""]
    for t in card["tasks"]:
        out += [f"## {t['task']} (version {t['version']}): {t['summary']}", "",
                f"{t['size']}, {t['n_runs']} runs; paired by {'patient' if t['pairing'] == 'unit' else 'seed'}; "
                f"hold force {t['hold_force_N']:g} N.", ""]
        out.append("| " + " | ".join(COLUMNS) + " |")
        out.append("|" + "|".join("---" for _ in COLUMNS) + "|")
        for row in task_rows(t, controllers):
            out.append("| " + " | ".join(row) + " |")
        out.append("")
    return "\n".join(out)


def print_summary(card: dict[str, Any]) -> None:
    """The per-task summary lines on stdout."""
    controllers = card["controllers"]
    width = max(len(c) for c in controllers)
    for t in card["tasks"]:
        print(f"{t['task']}@{t['version']} ({t['size']}): coverage, J/best geomean, worst, wins, diverged, failed")
        for row in task_rows(t, controllers):
            print(f"  {row[0]:<{width}}  {row[1]:>6}  {row[2]:>8}  {row[3]:<40}  {row[4]:>3}  {row[5]:>3}  {row[6]:>3}")


def figure(card: dict[str, Any], path: str | Path) -> None:
    """A controllers x tasks grid: colour log10 of the geometric-mean J/best, text ratio and coverage."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    controllers, tasks = card["controllers"], card["tasks"]
    grid = np.full((len(controllers), len(tasks)), np.nan)
    for j, t in enumerate(tasks):
        for i, c in enumerate(controllers):
            r = t["per_controller"][c]["geomean_ratio"]
            grid[i, j] = math.log10(r) if r > 0 and math.isfinite(r) else np.nan
    fig, ax = plt.subplots(figsize=(1.9 * len(tasks) + 2.5, 0.55 * len(controllers) + 1.6))
    finite = grid[np.isfinite(grid)]
    vmax = max(float(finite.max()) if finite.size else 1.0, 0.05)
    im = ax.imshow(np.where(np.isfinite(grid), grid, vmax), cmap="viridis_r", vmin=0.0, vmax=vmax, aspect="auto")
    for j, t in enumerate(tasks):
        for i, c in enumerate(controllers):
            e = t["per_controller"][c]
            text = f"{_num(e['geomean_ratio'])}\n{e['coverage']}/{e['cells']}"
            ax.text(j, i, text, ha="center", va="center", fontsize=8,
                    color="white" if np.isfinite(grid[i, j]) and grid[i, j] > 0.6 * vmax else "black")
    ax.set_xticks(range(len(tasks)), [f"{t['task']}@{t['version']}" for t in tasks], rotation=20)
    ax.set_yticks(range(len(controllers)), controllers)
    fig.colorbar(im, ax=ax, label="log10 J/best (geometric mean over cells)")
    ax.set_title("graspsim benchmark: J over the best, and cells best or within 10 %"
                 + (" (quick)" if card["quick"] else ""), fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
