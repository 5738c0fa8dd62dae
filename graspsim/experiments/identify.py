"""The identification study: how fast fldb-adaptive's estimator learns the tissue.

For each output/input noise level (the same percentage on both, by default 0, 1 and 5 %) and
seed, one closed-loop run of ``fldb-adaptive`` on the paper's 20-s grasp, the model wrong
(``--model-alpha``...), then the estimator replayed over the run
(:func:`graspsim.controllers.estimation.identification.replay`) for its estimate and covariance at every
sample. Reported per run:

* the convergence time: the first time after which alpha and beta both stay within
  ``tolerance`` (5 %) of the truth until the end (None: never);
* whether the truth stays inside the estimator's +-2 sigma band (the fraction of samples);
* the joint EKF's consistency: its NEES (:func:`graspsim.experiments.stats.nees`) of the state
  (x1, x2), of the parameters (ln alpha, ln beta) and of both, per sample, and per noise level
  its average over the seeds (ANEES) against the chi-square interval of a consistent filter:
  the fraction of samples inside it, and the time-mean ANEES (n for a consistent filter, far
  below n when its bands are too wide);
* the final estimates with their sigma, and J;
* with a probe (:class:`~graspsim.controllers.estimation.probe.ProbeSettings`), the same run
  without it: the probe's cost in J, J_probe - J_no_probe, on the same noise.

Figures (:func:`figure`): the estimates of one seed per noise level with their +-2 sigma bands,
the truth and the tolerance band, the convergence time marked.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import asdict, replace
from pathlib import Path
from typing import Any

import numpy as np

from graspsim.controllers import make
from graspsim.controllers.estimation.identification import KIND_EKF, log_covariances, replay
from graspsim.controllers.estimation.probe import ProbeSettings
from graspsim.errors import ConfigError
from graspsim.experiments.plan import code_version
from graspsim.experiments.stats import anees_band, nees
from graspsim.presets import Scenario
from graspsim.runner import run


def convergence_time(t: np.ndarray, estimate: np.ndarray, truth: Sequence[float], tolerance: float) -> float | None:
    """First time [s] after which every column of ``estimate`` (N, p) stays within ``tolerance`` of ``truth``."""
    rel = np.abs(estimate / np.asarray(truth, float) - 1.0)
    bad = np.nonzero(np.any(rel > tolerance, axis=1))[0]
    if bad.size == 0:
        return float(t[0])
    if bad[-1] == estimate.shape[0] - 1:
        return None
    return float(t[bad[-1] + 1])


def one_run(scenario: Scenario, options: dict[str, Any], *, tolerance: float = 0.05,
            backend: str = "ode", keep: bool = False) -> dict[str, Any]:
    """One fldb-adaptive run with its replayed estimator: the record (and the series if ``keep``)."""
    ctrl = make("fldb-adaptive", **options)
    r = run(ctrl, scenario, backend=backend)
    ep, s0 = ctrl.estimator_arrays
    joint = ep[0] == KIND_EKF
    rep = replay(ep, s0, r.y, r.u_cmd, keep_state=joint)
    n = r.u_cmd.shape[0]
    t = r.t[:n]
    est = rep["estimate"][:, :2]
    sig = np.sqrt(np.clip(np.stack([rep["covariance"][:, 0, 0], rep["covariance"][:, 1, 1]], axis=1), 0.0, None))
    truth = (scenario.tissue.alpha, scenario.tissue.beta)
    covered = np.mean(np.abs(est - np.asarray(truth)) <= 2.0 * sig, axis=0)
    out = {
        "seed": scenario.seed,
        "J": r.cost.total,
        "convergence_time_s": convergence_time(t, est, truth, tolerance),
        "covered_2sigma": {"alpha": float(covered[0]), "beta": float(covered[1])},
        "final": r.controller_info["estimates"],
    }
    if joint:
        out["nees_series"] = _nees_series(rep["raw"], ep, r.x[:n], truth)
        out["nees"] = {k: float(np.mean(v)) for k, v in out["nees_series"].items()}
    if keep:
        out["series"] = {"t": t, "estimate": est, "sigma": sig, "x1": r.x[:n, 0], "x1r": r.x_ref[:n, 0]}
    return out


NEES_BLOCKS = {"state": slice(0, 2), "parameters": slice(2, 4), "joint": slice(0, 4)}
"""The joint EKF's blocks whose NEES is reported: (x1, x2), (ln alpha, ln beta), all four."""
NEES_EVERY = 100
"""Every how many samples the NEES is kept (2000 samples of the 20-s grasp at 0.1 ms)."""


def _nees_series(raw: np.ndarray, params: np.ndarray, x: np.ndarray, truth) -> dict[str, np.ndarray]:
    """NEES per block of the joint EKF's corrected state at every NEES_EVERY-th sample."""
    raw = raw[::NEES_EVERY]
    P = log_covariances(raw, params)
    err = np.column_stack([raw[:, 0] - x[::NEES_EVERY, 0], raw[:, 1] - x[::NEES_EVERY, 1],
                           raw[:, 2] - np.log(truth[0]), raw[:, 3] - np.log(truth[1])])
    return {name: nees(err[:, blk], P[:, blk, blk]) for name, blk in NEES_BLOCKS.items()}


def nees_summary(runs: Sequence[dict[str, Any]], confidence: float = 0.95) -> dict[str, Any]:
    """Per block: the time-mean ANEES over ``runs``, its dimension, the interval of a consistent
    filter (:func:`anees_band`) and the fraction of samples whose ANEES lies inside it."""
    out = {}
    for name, blk in NEES_BLOCKS.items():
        dim = blk.stop - blk.start
        anees = np.mean([r["nees_series"][name] for r in runs], axis=0)
        lo, hi = anees_band(dim, len(runs), confidence)
        out[name] = {"dimension": dim, "mean_anees": float(np.mean(anees)), "band": [lo, hi],
                     "inside": float(np.mean((anees >= lo) & (anees <= hi))),
                     "below": float(np.mean(anees < lo)), "above": float(np.mean(anees > hi))}
    return out


def final_error(runs: Sequence[dict[str, Any]], truth: Sequence[float]) -> dict[str, dict[str, float]]:
    """The final estimates' relative error over the seeds, per parameter: its mean (the bias), the
    seeds' standard deviation, the mean's standard error (sd / sqrt(seeds)) and the largest |error|."""
    out = {}
    for name, true in zip(("alpha", "beta"), truth):
        e = np.array([r["final"][name] / true - 1.0 for r in runs])
        sd = float(np.std(e, ddof=1)) if e.size > 1 else 0.0
        out[name] = {"bias": float(np.mean(e)), "sd": sd, "standard_error": sd / math.sqrt(e.size),
                     "max_abs": float(np.max(np.abs(e)))}
    return out


PRIOR_STREAM = 20261223
"""The second word of a prior draw's seed sequence, ``(seed, PRIOR_STREAM)``: never the noise streams'."""


def prior_log_covariance(settings) -> np.ndarray:
    """The joint EKF's prior covariance of (ln alpha, ln beta) (2 x 2) from its settings."""
    if settings.initial_covariance is not None:
        n = 3 if settings.estimate_damping else 2
        return np.asarray(settings.initial_covariance, dtype=float).reshape(n, n)[:2, :2]
    return np.diag(np.square(np.asarray(settings.initial_std[2:4], dtype=float)))


def prior_draw(scenario: Scenario, settings, seed: int) -> Scenario:
    """``scenario`` with its belief's (alpha, beta) drawn from the joint EKF's prior about the truth.

    ln alpha_model = ln alpha + e_a, ln beta_model = ln beta + e_b, (e_a, e_b) ~ N(0, P0): so the
    filter's initial error is distributed as it assumes, which a consistency (NEES) test requires
    (started at the truth, the error along what the data cannot tell is 0 while P0 says 0.7,
    and the NEES falls below its dimension for that alone).
    """
    rng = np.random.default_rng([seed, PRIOR_STREAM])
    e = rng.multivariate_normal(np.zeros(2), prior_log_covariance(settings))
    truth = scenario.tissue
    model = replace(scenario.belief, alpha=truth.alpha * math.exp(e[0]), beta=truth.beta * math.exp(e[1]))
    return replace(scenario, model=model)


def study(scenario: Scenario, *, estimator: str = "joint_ekf", noise_levels: Sequence[float] = (0.0, 1.0, 5.0),
          seeds: Sequence[int] = (0, 1, 2), probe: ProbeSettings = ProbeSettings(), tolerance: float = 0.05,
          options: dict[str, Any] | None = None, backend: str = "ode", prior_draws: bool = False) -> dict[str, Any]:
    """Every run of the study: ``{"config", "levels": [{noise, runs, median_convergence_s, ...}], "series"}``.

    ``series`` holds the first seed's estimates per noise level, for :func:`figure`. With
    ``prior_draws`` (the joint EKF only) each seed's belief is :func:`prior_draw`'s.
    """
    if prior_draws and estimator != "joint_ekf":
        raise ConfigError("--prior-draws", estimator, "allowed: only with the joint EKF (estimator=joint_ekf)")
    opts = dict(options or {})
    opts["estimator"] = estimator
    probed = probe.signal != "none" and probe.amplitude > 0
    built = make("fldb-adaptive", **opts)  # bad options are refused here, before any run
    prior_settings = built.ekf if prior_draws else None
    levels = []
    series = {}
    for lvl in noise_levels:
        runs = []
        for i, seed in enumerate(seeds):
            sc = scenario.with_noise(lvl, lvl, seed=seed)
            if prior_draws:
                sc = prior_draw(sc, prior_settings, seed)
            rec = one_run(sc, {**opts, "probe": probe}, tolerance=tolerance, backend=backend, keep=i == 0)
            if prior_draws:
                rec["model"] = {"alpha": sc.belief.alpha, "beta": sc.belief.beta}
            if probed:
                base = one_run(sc, opts, tolerance=tolerance, backend=backend)
                rec["J_without_probe"] = base["J"]
                rec["probe_cost_J"] = rec["J"] - base["J"]
                rec["convergence_time_without_probe_s"] = base["convergence_time_s"]
            if i == 0:
                series[lvl] = rec.pop("series")
            runs.append(rec)
        nees_part = {"nees": nees_summary(runs)} if runs and "nees_series" in runs[0] else {}
        for rec in runs:
            rec.pop("nees_series", None)
        times = [r["convergence_time_s"] for r in runs]
        done = [x for x in times if x is not None]
        levels.append({
            "noise_pct": lvl,
            "runs": runs,
            "converged": len(done),
            "median_convergence_s": float(np.median(done)) if len(done) == len(times) else None,
            "max_convergence_s": max(done) if len(done) == len(times) else None,
            "mean_J": float(np.mean([r["J"] for r in runs])),
            "final_error": final_error(runs, (scenario.tissue.alpha, scenario.tissue.beta)),
            **({"mean_probe_cost_J": float(np.mean([r["probe_cost_J"] for r in runs]))} if probed else {}),
            **nees_part,
        })
    config = {"scenario": scenario.as_dict(), "estimator": estimator, "version": code_version(),
              "estimator_settings": asdict(built.ekf if estimator == "joint_ekf" else built.rls),
              "options": {k: (asdict(v) if hasattr(v, "__dataclass_fields__") else v) for k, v in opts.items()},
              "probe": asdict(probe), "noise_levels": list(noise_levels), "seeds": list(seeds),
              "tolerance": tolerance, "backend": backend, "prior_draws": prior_draws}
    return {"config": config, "levels": levels, "series": series}


def figure(result: dict[str, Any], path: str | Path) -> None:
    """Estimates of alpha and beta with +-2 sigma bands, the truth and the tolerance band, per noise level."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    cfg = result["config"]
    tis = cfg["scenario"]["tissue"]
    truth = (tis["alpha"], tis["beta"])
    tol = cfg["tolerance"]
    levels = result["levels"]
    fig, axes = plt.subplots(len(levels), 2, figsize=(11, 2.6 * len(levels)), sharex=True, squeeze=False)
    for row, lvl in enumerate(levels):
        s = result["series"][lvl["noise_pct"]]
        t = s["t"]
        step = max(1, t.size // 4000)
        tc = lvl["runs"][0]["convergence_time_s"]
        for col, (name, unit) in enumerate((("alpha", "N"), ("beta", "1/m"))):
            ax = axes[row, col]
            e = s["estimate"][::step, col]
            sg = s["sigma"][::step, col]
            ax.fill_between(t[::step], e - 2 * sg, e + 2 * sg, color="C0", alpha=0.25, lw=0, label="±2σ")
            ax.plot(t[::step], e, color="C0", lw=1.2, label=f"{cfg['estimator']} estimate")
            ax.axhline(truth[col], color="k", lw=1, label="truth")
            ax.axhspan(truth[col] * (1 - tol), truth[col] * (1 + tol), color="0.6", alpha=0.25, lw=0,
                       label=f"±{tol:.0%}")
            if tc is not None:
                ax.axvline(tc, color="C3", ls="--", lw=1, label=f"within {tol:.0%} from {tc:.2f} s")
            lo = min(truth[col] * 0.3, float(np.min(e)))
            hi = max(truth[col] * 1.7, float(np.max(e)))
            ax.set_ylim(max(0.0, lo), hi)
            ax.set_ylabel(f"{name} [{unit}]")
            ax.set_title(f"noise {lvl['noise_pct']:g} % in / {lvl['noise_pct']:g} % out, seed {lvl['runs'][0]['seed']}",
                         fontsize=9)
            if row == 0:
                ax.legend(fontsize=7, loc="upper right")
            tw = ax.twinx()
            tw.plot(t[::step], 1e3 * s["x1r"][::step], color="0.5", lw=0.6, ls=":")
            tw.set_ylabel("x1r [mm]", fontsize=7, color="0.5")
            tw.tick_params(labelsize=7, colors="0.5")
    for ax in axes[-1]:
        ax.set_xlabel("t [s]")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def summary_lines(result: dict[str, Any]) -> list[str]:
    """A short table: per noise level, convergence times, 2-sigma coverage, J and the probe's cost."""
    cfg = result["config"]
    lines = [f"fldb-adaptive with the {cfg['estimator']} estimator; within {cfg['tolerance']:.0%} of the truth "
             f"(alpha {cfg['scenario']['tissue']['alpha']:g}, beta {cfg['scenario']['tissue']['beta']:g})"
             + ("; each seed's belief drawn from the joint EKF's prior" if cfg.get("prior_draws") else "")
             + ", per noise level:",
             "noise %  seeds converged  t_conv median / max [s]   2σ coverage a/b   mean J      probe ΔJ"]
    for lvl in result["levels"]:
        cov = np.mean([[r["covered_2sigma"]["alpha"], r["covered_2sigma"]["beta"]] for r in lvl["runs"]], axis=0)
        med = ("never" if lvl["median_convergence_s"] is None
               else f"{lvl['median_convergence_s']:.3f} / {lvl['max_convergence_s']:.3f}")
        pc = f"{lvl['mean_probe_cost_J']:.3e}" if "mean_probe_cost_J" in lvl else "-"
        lines.append(f"{lvl['noise_pct']:7g}  {lvl['converged']:>2d}/{len(lvl['runs']):<2d}          {med:<24s}  "
                     f"{cov[0]:.2f} / {cov[1]:.2f}       {lvl['mean_J']:.3e}  {pc}")
    lines += ["", "final estimate over the seeds: bias (mean relative error) +- its standard error, the seeds' sd, "
                  "the largest |error|",
              "noise %  alpha                                  beta"]
    for lvl in result["levels"]:
        fe = lvl["final_error"]
        cells = [f"{e['bias']:+7.2%} +- {e['standard_error']:5.2%} sd {e['sd']:5.2%} max {e['max_abs']:5.2%}"
                 for e in (fe["alpha"], fe["beta"])]
        lines.append(f"{lvl['noise_pct']:7g}  " + "   ".join(cells))
    if any("nees" in lvl for lvl in result["levels"]):
        lines += ["", "joint EKF consistency: ANEES over the seeds (n for a consistent filter), "
                      "fraction of samples inside its 95 % chi-square interval",
                  "noise %  state (n=2)        parameters (n=2)   joint (n=4)"]
        for lvl in result["levels"]:
            if "nees" in lvl:
                cells = [f"{lvl['nees'][b]['mean_anees']:8.3g} {lvl['nees'][b]['inside']:5.0%}    "
                         for b in NEES_BLOCKS]
                lines.append(f"{lvl['noise_pct']:7g}  " + "".join(cells))
    return lines


def jsonable(result: dict[str, Any]) -> dict[str, Any]:
    """The result without the series (arrays), for results.json."""
    return {k: v for k, v in result.items() if k != "series"}


__all__ = ["convergence_time", "figure", "final_error", "jsonable", "nees_summary", "one_run", "prior_draw",
           "prior_log_covariance", "study", "summary_lines"]
