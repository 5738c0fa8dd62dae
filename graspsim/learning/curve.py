"""The learning curve of ``graspsim train`` as a figure."""

from __future__ import annotations

from pathlib import Path


def plot_curve(curve: list[dict], path: Path) -> None:
    """Geometric-mean J of the evaluation episodes against the training rollouts."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 3.6), dpi=120)
    ax.semilogy([r["rollouts"] for r in curve], [r["geomean_J"] for r in curve], "o-", ms=3)
    ax.set_xlabel("training rollouts (20-s grasps)")
    ax.set_ylabel("geometric-mean J (evaluation episodes)")
    ax.set_title("ARS on a linear policy")
    ax.grid(True, which="both", alpha=0.3)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
