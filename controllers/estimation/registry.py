"""The estimators a feedback controller takes as ``estimator=``: one name space for every controller.

A name means the same estimator wherever it is accepted. Each controller accepts the subset that
its law can use (:data:`ACCEPTED`) and refuses the others with the reason; every estimator assumes
the scenario's noise levels unless its settings say otherwise, and uses the velocity wherever the
scenario measures it (``conventions.measurement``).
"""

from __future__ import annotations

from graspsim.errors import ConfigError

ESTIMATORS: dict[str, str] = {
    "measurement": "no filter: the measured position (and velocity, where measured) as the state",
    "ekf": "the state EKF (x1, x2 [, internal states]) on what the scenario measures, the model's "
           "parameters fixed (graspsim.controllers.estimation.state_ekf)",
    "joint_ekf": "the joint EKF of the state and the law's parameters (ln alpha, ln beta [, ln d]) "
                 "on what the scenario measures (graspsim.controllers.estimation.identification)",
    "rls": "grid recursive least squares with forgetting on the filtered Eq. 1: the parameters "
           "alpha, beta [, d], no state (graspsim.controllers.estimation.identification)",
}
"""Every estimator by name, with what it estimates from what."""

ONLINE = ("joint_ekf", "rls")
"""The online estimators of the tissue's parameters (:mod:`graspsim.controllers.estimation.identification`)."""

ACCEPTED: dict[str, tuple[tuple[str, ...], str]] = {
    "mpc": (("ekf", "measurement"), "it plans from a state with the model's parameters; "
            "mpc-adaptive is the MPC on the joint EKF"),
    "mpc-robust": (("ekf", "measurement", "joint_ekf"), "its tree plans from a state; the joint EKF "
                   "re-centres the tree with adapt"),
    "fldb-adaptive": (ONLINE, "it needs the parameters' estimates; "
                      "fldb-adaptive@model=truth is its twin with learning off"),
}
"""Per controller family: (the names it accepts, why those)."""


def require_estimator(controller: str, name: object) -> str:
    """``name`` if ``controller`` accepts it; otherwise a :class:`ConfigError` that names the value,
    the names this controller accepts and why, or every estimator if ``name`` is none of them."""
    accepted, why = ACCEPTED[controller]
    if name in accepted:
        return str(name)
    if name in ESTIMATORS:
        raise ConfigError("estimator", name, f"allowed for {controller}: {', '.join(accepted)} ({why})")
    raise ConfigError("estimator", name, f"allowed: one of {', '.join(ESTIMATORS)} "
                                         f"({controller}: {', '.join(accepted)})")
