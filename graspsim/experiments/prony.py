"""Which Prony terms of a relaxing tissue can the paper's grasp tell apart? Fisher information of g.

The QLV force (:mod:`graspsim.tissues.qlv`) is affine in the relaxation fractions g_i for the
jaw's motion: F = F_e(p) + sum_i g_i (z_i - F_e(p)), z_i the elastic force that term i still
remembers, a filter of p alone (z_i' = F_e'(p) p' - z_i / tau_i). A learner that puts Prony terms
on a fixed, log-spaced tau basis estimates g_i linearly; whether it can is a property of the
grasp, measured here by the Fisher information of g along the trajectory, two ways:

* **equation error** (the state known, the input noise the only error): the regression
  u - m p'' - d p' - F_e(p) = sum_i g_i phi_i + w, phi_i = z_i - F_e(p), w the input noise of
  std sigma_w held per sample: I_ee = sum_k phi_k phi_k^T / sigma_w^2;
* **output error** (the input known, the measurement noise the only error): the sensitivities
  of the measured position and velocity to g_i under the grasp's force history, by central
  differences of the plant's RK4, I_oe = sum_k J_k^T R^-1 J_k, R = diag(sigma_p^2, sigma_v^2).

Each ignores the other's noise, and more noise is less information, so the estimator that sees
both can do no better than either: std(g_i) >= max of the two Cramer-Rao bounds
sqrt((I^-1)_ii). A term whose bound is comparable to its g cannot be told from its neighbours;
the eigenvectors of I say which combinations can. The grasp's force history is the
feedforward of Eq. 1 on the truth (open loop), the noise levels the scenario's scaling
(``conventions``: percent of the peak force, of the maximal position and velocity).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import replace
from typing import Any

import numpy as np

from graspsim import tissues
from graspsim.controllers import make
from graspsim.errors import ConfigError, require_positive
from graspsim.presets import Scenario
from graspsim.runner import run
from graspsim.tissues import dynamics as D
from graspsim.tissues.exponential import tissue_force

FD_STEP = 1e-4
"""Central-difference step in g [-]: the plant is smooth in g (affine in its force), so the
truncation error is O(step^2) of the second derivative, far below the noise's scale."""


def _check(taus: Sequence[float], g: Sequence[float]) -> None:
    if len(taus) != len(g) or not taus:
        raise ConfigError("g", list(g), f"allowed: one fraction per time constant ({len(taus)})")
    for i, t in enumerate(taus):
        require_positive(f"tau[{i}]", t)


def information(scenario: Scenario, taus: Sequence[float], g: Sequence[float], noise_pct: float) -> dict[str, Any]:
    """The Fisher information of g on the tau basis along the grasp, and the Cramer-Rao bounds.

    Args:
        scenario: the grasp (reference, conventions, jaw and elastic law alpha, beta of its tissue).
        taus: the Prony basis' time constants [s].
        g: the fractions at which the information is evaluated (sum < 1).
        noise_pct: input and output noise level in % of full scale (as ``--input-noise``).

    Returns:
        dict with ``taus``, ``g``, the two informations (``equation_error``, ``output_error``),
        per term the bounds ``crb_std`` of each and their maximum ``std_lower_bound``, the
        correlations of the tighter bound, and the eigen-decomposition of the output-error
        information (``eigenvalues``, ``eigenvectors`` as columns, ``eigen_std``).
    """
    _check(taus, g)
    require_positive("noise_pct", noise_pct)
    tis = scenario.tissue
    truth = tissues.make("qlv", alpha=tis.alpha, beta=tis.beta, g=tuple(g), tau=tuple(taus))
    sc = replace(scenario, plant_tissue=truth, model_tissue=truth)
    r = run(make("feedforward"), sc)  # noise-free: the exact inverse of the truth along x_r
    forces = r.u_cmd
    dt = sc.conventions.sample_period
    jaw = {"mass": tis.mass, "damping": tis.damping}
    x = D.simulate(truth, forces, h=dt, **jaw)[1:]
    n = len(taus)
    # equation error: phi_i = z_i - F_e(p) along the noise-free trajectory
    fe = tissue_force(x[:, 0], tis.alpha, tis.beta)
    phi = x[:, 2:2 + n] - fe[:, None]
    sw = noise_pct / 100 * tis.peak_force
    i_ee = phi.T @ phi / sw**2
    # output error: central differences of (p, v) in each g_i under the same forces
    sp = noise_pct / 100 * tis.max_position
    sv = noise_pct / 100 * tis.max_velocity
    jac = np.zeros((x.shape[0], 2, n))
    for i in range(n):
        hi = [*g]
        lo = [*g]
        hi[i] += FD_STEP
        lo[i] -= FD_STEP
        xp = D.simulate(replace(truth, g=tuple(hi)), forces, h=dt, **jaw)[1:, :2]
        xm = D.simulate(replace(truth, g=tuple(lo)), forces, h=dt, **jaw)[1:, :2]
        jac[:, :, i] = (xp - xm) / (2 * FD_STEP)
    i_oe = jac[:, 0].T @ jac[:, 0] / sp**2 + jac[:, 1].T @ jac[:, 1] / sv**2
    crb_ee = np.sqrt(np.diag(np.linalg.pinv(i_ee)))
    crb_oe = np.sqrt(np.diag(np.linalg.pinv(i_oe)))
    bound = np.maximum(crb_ee, crb_oe)
    tighter = i_oe if np.sum(crb_oe) >= np.sum(crb_ee) else i_ee
    cov = np.linalg.pinv(tighter)
    sd = np.sqrt(np.diag(cov))
    corr = cov / np.outer(sd, sd)
    w, v = np.linalg.eigh(i_oe)
    return {"taus": list(map(float, taus)), "g": list(map(float, g)), "noise_pct": float(noise_pct),
            "equation_error": i_ee.tolist(), "output_error": i_oe.tolist(),
            "crb_std": {"equation_error": crb_ee.tolist(), "output_error": crb_oe.tolist()},
            "std_lower_bound": bound.tolist(), "correlation": corr.tolist(),
            "eigenvalues": w.tolist(), "eigenvectors": v.tolist(),
            "eigen_std": (1.0 / np.sqrt(np.clip(w, 1e-300, None))).tolist()}


def summary_lines(result: dict[str, Any]) -> list[str]:
    """The bound per term and the output-error information's principal directions, as a table."""
    lines = [f"Prony basis at {result['noise_pct']:g} % noise: Cramer-Rao bounds on std(g_i) "
             "(equation error, output error; the estimator's std is at least the larger)",
             "tau [s]    g      std ee     std oe     >= std    std / g"]
    for t, gi, a, b, lb in zip(result["taus"], result["g"], result["crb_std"]["equation_error"],
                                result["crb_std"]["output_error"], result["std_lower_bound"]):
        lines.append(f"{t:7.3g}  {gi:6.3f}  {a:9.3g}  {b:9.3g}  {lb:9.3g}  {lb / gi if gi else float('inf'):8.3g}")
    lines += ["", "output-error information, principal directions (std along each, then the direction over g_i):"]
    for s, col in zip(result["eigen_std"], np.array(result["eigenvectors"]).T):
        lines.append(f"std {s:9.3g}  " + " ".join(f"{c:+.2f}" for c in col))
    return lines


__all__ = ["FD_STEP", "information", "summary_lines"]
