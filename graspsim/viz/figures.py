"""The paper's figures as PNG files (matplotlib, Agg backend; never imported by the library core).

* :func:`figure_tissue_reference` -- Fig. 2: the force-displacement law (Eq. 1's
  tissue force) and the ramp-hold-ramp reference;
* :func:`figure_condition` -- Figs. 3-5: position, velocity and applied force of
  each controller under one noise condition;
* :func:`figure_map` -- Fig. 6: the winner per cell of the noise plane (hatched
  where the paired test is not significant) and log10 mean J per controller;
* :func:`figure_mpc_study` -- Sec. V-E: MPC's J and solve time against t_p and t_a.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Mapping, Sequence

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

COLORS = {"pid": "tab:red", "fldb": "tab:green", "olopt": "tab:blue", "mpc": "tab:purple", "feedforward": "tab:gray",
          "mpc_rti": "tab:pink", "mpc_fast": "goldenrod"}
LABELS = {"pid": "PID", "fldb": "FLDB", "olopt": "OLOPT", "mpc": "MPC", "feedforward": "feedforward",
          "mpc_rti": "MPC (RTI, 1 kHz)", "mpc_fast": "MPC (10-ms re-plan)"}


_OTHER_COLORS = ("tab:orange", "tab:brown", "tab:pink", "tab:olive", "tab:cyan", "black", "gold", "navy")
"""For controllers outside COLORS (variants such as ``mpc@applied_horizon=0.1``): none of COLORS' colours."""


def _color(name: str, i: int) -> str:
    return COLORS.get(name, _OTHER_COLORS[i % len(_OTHER_COLORS)])


def figure_tissue_reference(scenario, path: str | Path) -> None:
    """Fig. 2: tissue force F(p) = alpha (exp(beta p) - 1) (Eq. 1) and the reference x_r(t), u_r(t)."""
    from graspsim.tissues.exponential import tissue_force

    tissue = scenario.tissue
    ref = scenario.reference
    p = np.linspace(0.0, tissue.max_position, 400)
    t = np.linspace(0.0, scenario.reference_spec.t_final, 4001)
    x1r, x2r, _ = ref.evaluate(t)
    fig, ax = plt.subplots(1, 3, figsize=(13, 3.6), constrained_layout=True)
    ax[0].plot(p * 1e3, tissue_force(p, tissue.alpha, tissue.beta), "k")
    ax[0].axhline(scenario.reference_spec.hold_force_fraction * tissue.peak_force, ls=":", c="gray")
    ax[0].set(xlabel="displacement p [mm]", ylabel="tissue force [N]", title="force-displacement (liver)")
    ax[1].plot(t, x1r * 1e3, "k")
    ax[1].set(xlabel="t [s]", ylabel="x1r [mm]", title="reference position")
    ax[2].plot(t, x2r * 1e3, "k", label="x2r [mm/s]")
    ax2 = ax[2].twinx()
    ax2.plot(t, ref.steady_input(t), c="tab:orange", label="u_r [N]")
    ax[2].set(xlabel="t [s]", ylabel="x2r [mm/s]", title="reference velocity and u_r (Eq. 5)")
    ax2.set_ylabel("u_r [N]", color="tab:orange")
    fig.suptitle("Fig. 2: tissue law and grasp reference")
    fig.savefig(path, dpi=110)
    plt.close(fig)


def figure_condition(traces: Mapping[str, Mapping[str, np.ndarray]], reference: Mapping[str, np.ndarray],
                     path: str | Path, *, title: str, costs: Mapping[str, float] | None = None) -> None:
    """Figs. 3-5: rows position [mm], velocity [mm/s], applied force [N]; one line per controller.

    Args:
        traces: controller -> {"t" (n,), "x1", "x2", "u"} (true state, applied force).
        reference: {"t", "x1r", "x2r", "ur"}.
        costs: controller -> J, shown in the legend.
    """
    fig, ax = plt.subplots(3, 1, figsize=(10, 8.5), sharex=True, constrained_layout=True)
    for i, (name, tr) in enumerate(traces.items()):
        lab = LABELS.get(name, name) + (f" (J={costs[name]:.3e})" if costs and name in costs else "")
        c = _color(name, i)
        ax[0].plot(tr["t"], tr["x1"] * 1e3, c=c, lw=0.8, label=lab)
        ax[1].plot(tr["t"], tr["x2"] * 1e3, c=c, lw=0.6)
        ax[2].plot(tr["t"], tr["u"], c=c, lw=0.4, alpha=0.8)
    ax[0].plot(reference["t"], reference["x1r"] * 1e3, "k--", lw=1, label="reference")
    ax[1].plot(reference["t"], reference["x2r"] * 1e3, "k--", lw=1)
    ax[2].plot(reference["t"], reference["ur"], "k--", lw=1)
    ax[0].set_ylabel("position [mm]")
    ax[1].set_ylabel("velocity [mm/s]")
    ax[2].set_ylabel("applied force [N]")
    ax[2].set_xlabel("t [s]")
    ax[0].legend(fontsize=8, ncol=3)
    fig.suptitle(title)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def figure_map(win: np.ndarray, significant: np.ndarray, logj: Mapping[str, np.ndarray],
               inputs: Sequence[float], outputs: Sequence[float], controllers: Sequence[str],
               path: str | Path, *, title: str = "Fig. 6: best controller over the noise plane",
               xlabel: str = "input noise [% of peak force]", ylabel: str = "output noise [% of max position]",
               log_axes: bool | tuple[bool, bool] = False) -> None:
    """Winner per cell (hatched: not significant) and heat maps of log10 mean J per controller.

    Args:
        win: (n_output, n_input) index into ``controllers``.
        significant: (n_output, n_input) bool.
        logj: controller -> (n_output, n_input) log10 mean J (NaN where a run diverged).
        log_axes: the cells are log-spaced (``graspsim mismatch``'s scales): drawn evenly in log10,
            ticks labelled with the values; a pair (x, y) for one log axis (the QLV form's tau scale)
            beside a linear one, ticks at the cells.
    """
    from matplotlib.colors import ListedColormap
    from matplotlib.patches import Patch

    labels_x, labels_y = list(inputs), list(outputs)
    log_x, log_y = (log_axes, log_axes) if isinstance(log_axes, bool) else tuple(log_axes)
    if log_x:
        inputs = [math.log10(v) for v in inputs]
    if log_y:
        outputs = [math.log10(v) for v in outputs]
    log_axes = log_x or log_y
    n = len(controllers)
    fig, axes = plt.subplots(1, 1 + n, figsize=(4.2 * (1 + n), 4), constrained_layout=True)
    ext = _extent(inputs, outputs)
    cmap = ListedColormap([_color(c, i) for i, c in enumerate(controllers)])
    ax = axes[0]
    ax.imshow(win, origin="lower", extent=ext, cmap=cmap, vmin=-0.5, vmax=n - 0.5, aspect="auto")
    di = (inputs[1] - inputs[0]) if len(inputs) > 1 else 1.0
    do = (outputs[1] - outputs[0]) if len(outputs) > 1 else 1.0
    for j, o in enumerate(outputs):
        for i, x in enumerate(inputs):
            if not significant[j, i]:
                ax.add_patch(plt.Rectangle((x - di / 2, o - do / 2), di, do, fill=False, hatch="///",
                                           ec="white", lw=0))
    ax.set(xlabel=xlabel, ylabel=ylabel, title="winner (mean J)")
    handles = [Patch(color=_color(c, i), label=LABELS.get(c, c)) for i, c in enumerate(controllers)]
    handles.append(Patch(facecolor="lightgray", hatch="///", ec="white", label="not significant"))
    ax.legend(handles=handles, fontsize=7, loc="upper left", framealpha=0.8)
    finite = np.concatenate([v[np.isfinite(v)] for v in logj.values()] or [np.zeros(1)])
    vmin, vmax = (float(finite.min()), float(finite.max())) if finite.size else (0.0, 1.0)
    for k, c in enumerate(controllers):
        a = axes[1 + k]
        im = a.imshow(logj[c], origin="lower", extent=ext, vmin=vmin, vmax=vmax, cmap="viridis", aspect="auto")
        a.set(xlabel=xlabel.split(" [")[0] + (" [%]" if not log_axes else ""), title=f"log10 J, {LABELS.get(c, c)}")
    if log_axes:
        for a in axes:
            a.set_xticks(inputs, [f"{v:.2g}" for v in labels_x], fontsize=7)
            a.set_yticks(outputs, [f"{v:.2g}" for v in labels_y], fontsize=7)
    fig.colorbar(im, ax=axes[1:], shrink=0.8, label="log10 mean J (blank: diverged)")
    fig.suptitle(title)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def figure_learning(ratios: Mapping[str, np.ndarray], knowns: Mapping[str, str], xs: Sequence[float],
                    ys: Sequence[float], path: str | Path, *, title: str, xlabel: str, ylabel: str,
                    factor: float = 1.1) -> None:
    """Per learning controller, log10 of J over the known-model J, cells within
    ``factor`` outlined, the ratio written in each cell. ``ratios``: name -> (len(ys), len(xs))."""
    n = len(ratios)
    fig, axes = plt.subplots(1, n, figsize=(max(6.5, 4.6 * n), 4.6), constrained_layout=True, squeeze=False)
    lx, ly = [math.log10(v) for v in xs], [math.log10(v) for v in ys]
    ext = _extent(lx, ly)
    dx = (lx[1] - lx[0]) if len(lx) > 1 else 1.0
    dy = (ly[1] - ly[0]) if len(ly) > 1 else 1.0
    im = None
    for a, (name, r) in zip(axes[0], ratios.items()):
        lr = np.log10(np.where(np.isfinite(r) & (r > 0), r, np.nan))
        im = a.imshow(lr, origin="lower", extent=ext, vmin=-1.0, vmax=3.0, cmap="RdYlGn_r", aspect="auto")
        for j, y in enumerate(ly):
            for i, x in enumerate(lx):
                v = r[j, i]
                a.text(x, y, "inf" if not np.isfinite(v) else f"{v:.2g}", ha="center", va="center", fontsize=6)
                if v <= factor:
                    a.add_patch(plt.Rectangle((x - dx / 2, y - dy / 2), dx, dy, fill=False, ec="black", lw=1.2))
        a.set(xlabel=xlabel, ylabel=ylabel)
        a.set_title(f"{name} / {knowns[name]}", fontsize=9)
        a.set_xticks(lx, [f"{v:.2g}" for v in xs], fontsize=7)
        a.set_yticks(ly, [f"{v:.2g}" for v in ys], fontsize=7)
    fig.colorbar(im, ax=axes[0].tolist(), shrink=0.8,
                 label=f"log10 J / J(known model); outlined: within {100 * (factor - 1):.0f} %")
    fig.suptitle(title, fontsize=10)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _extent(inputs, outputs):
    def edges(v):
        v = list(v)
        d = (v[1] - v[0]) if len(v) > 1 else 1.0
        return v[0] - d / 2, v[-1] + d / 2

    x0, x1 = edges(inputs)
    y0, y1 = edges(outputs)
    return (x0, x1, y0, y1)


def figure_mpc_study(points: Sequence[Mapping], path: str | Path, *, reference_costs: Mapping[str, Mapping[str, float]]
                     | None = None) -> None:
    """J and median solve time against t_p (one line per t_a), one column per condition.

    Args:
        points: dicts with condition, prediction_horizon, applied_horizon, mean, low, high, solve_median_s.
        reference_costs: condition -> {controller: mean J} drawn as horizontal lines (e.g. olopt).
    """
    conds = list(dict.fromkeys(p["condition"] for p in points))
    fig, axes = plt.subplots(2, len(conds), figsize=(5 * len(conds), 7), squeeze=False, constrained_layout=True)
    for k, cond in enumerate(conds):
        pts = [p for p in points if p["condition"] == cond]
        tas = sorted({p["applied_horizon"] for p in pts})
        for i, ta in enumerate(tas):
            row = sorted((p for p in pts if p["applied_horizon"] == ta), key=lambda p: p["prediction_horizon"])
            tp = [p["prediction_horizon"] for p in row]
            m = np.array([p["mean"] for p in row])
            lo = np.array([p["low"] for p in row])
            hi = np.array([p["high"] for p in row])
            err = np.vstack([m - lo, hi - m])
            err = np.where(np.isfinite(err), err, 0.0)
            axes[0, k].errorbar(tp, m, yerr=err, marker="o", capsize=3, label=f"t_a = {ta:g} s", c=f"C{i}")
            st = [p.get("solve_median_s") for p in row]
            if any(s is not None for s in st):
                axes[1, k].plot(tp, [np.nan if s is None else s * 1e3 for s in st], marker="o", c=f"C{i}")
        for name, val in (reference_costs or {}).get(cond, {}).items():
            axes[0, k].axhline(val, ls="--", c=_color(name, 0), label=f"{LABELS.get(name, name)}")
        axes[0, k].set(yscale="log", title=cond, ylabel="mean J (95 % interval)")
        axes[1, k].set(xlabel="prediction horizon t_p [s]", ylabel="median solve time [ms]", yscale="log")
        axes[0, k].legend(fontsize=8)
    fig.suptitle("MPC: cost against horizons, solve time as the price (Sec. V-E)")
    fig.savefig(path, dpi=110)
    plt.close(fig)
