"""A linear policy on the observation, its file format, and its compiled law.

The policy is u = peak clip(w . o + b, -1, 1) at every control instant, held for the control
period, with o the observation of :mod:`graspsim.controllers.policy.observation`. It is what
``graspsim train`` learns (Augmented Random Search, :mod:`graspsim.learning.ars`) and what the
``policy`` controller runs on the compiled loop as the law ``LINEAR_POLICY``.

File format (JSON, UTF-8)::

    {"format": "graspsim-policy", "version": 1, "kind": "linear",
     "layout": {"preview": 10, "control_period": 0.001, "normalize": true,
                "measurement": "position_velocity"},
     "signature": "<ObservationLayout.signature()>",
     "weights": [w_0, ..., w_{P+6}], "bias": b,
     "metadata": {...}}

``signature`` is checked on load: a file whose layout is not the one its weights were made for
(edited by hand, or of another version of the layout) is refused, as is a weight vector of
another length than the layout's observation.
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from numba.extending import register_jitable

from graspsim.controllers.core.lawparams import LINEAR_POLICY_AT, LinearPolicyParams
from graspsim.controllers.policy.observation import ObservationLayout, fill_observation, scales
from graspsim.errors import ConfigError

FORMAT = "graspsim-policy"
VERSION = 1


@dataclass(frozen=True, eq=False)
class LinearPolicy:
    """w, b over an observation layout: u = peak clip(w . o + b, -1, 1)."""

    layout: ObservationLayout
    weights: np.ndarray
    bias: float = 0.0
    metadata: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        w = np.ascontiguousarray(np.asarray(self.weights, dtype=float).ravel())
        if w.shape != (self.layout.size,):
            raise ConfigError("weights", list(np.shape(self.weights)),
                              f"allowed: {self.layout.size} values, one per observation entry of the layout")
        if not np.all(np.isfinite(w)) or not math.isfinite(float(self.bias)):
            raise ConfigError("weights", "non-finite", "allowed: finite weights and bias")
        object.__setattr__(self, "weights", w)
        object.__setattr__(self, "bias", float(self.bias))

    @classmethod
    def feedforward(cls, layout: ObservationLayout) -> "LinearPolicy":
        """The static feedforward u = u_r (Eq. 5 on the belief): weight 1 on the reference force
        (normalized layout: u_r / peak, times the peak). ``graspsim train`` starts from it."""
        w = np.zeros(layout.size)
        w[4] = 1.0 if layout.normalize else 0.0
        return cls(layout, w, 0.0)

    @property
    def theta(self) -> np.ndarray:
        """(w, b) as one vector: what the law's record holds and what ARS searches."""
        return np.r_[self.weights, self.bias]

    def with_theta(self, theta, **metadata) -> "LinearPolicy":
        theta = np.asarray(theta, dtype=float)
        return LinearPolicy(self.layout, theta[:-1], float(theta[-1]), {**self.metadata, **metadata})

    def act(self, obs, peak: float) -> float:
        """The force [N] for one observation (the compiled law's own arithmetic)."""
        return linear_action(self.theta, np.asarray(obs, dtype=float), peak)

    def law_params(self, scenario) -> LinearPolicyParams:
        """The compiled law's record on ``scenario`` (its M, scales and actuator limit)."""
        m = self.layout.check(scenario)
        sx, sv, su = scales(self.layout, scenario)
        return LinearPolicyParams(steps=m, peak=scenario.tissue.peak_force, sx=sx, sv=sv, su=su,
                                  n_obs=self.layout.size, weights=self.theta)

    # ------------------------------------------------------------------ the file
    def to_dict(self) -> dict:
        return {"format": FORMAT, "version": VERSION, "kind": "linear", "layout": self.layout.as_dict(),
                "signature": self.layout.signature(), "weights": self.weights.tolist(), "bias": self.bias,
                "metadata": self.metadata}

    def save(self, path) -> Path:
        """Write the policy file atomically (a temporary file renamed into place)."""
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(path.name + ".tmp")
        tmp.write_text(json.dumps(self.to_dict(), indent=1) + "\n")
        os.replace(tmp, path)
        return path

    @classmethod
    def load(cls, path, field: str = "path") -> "LinearPolicy":
        """Read a policy file; ConfigError naming ``field`` for a missing, unreadable or mismatched file."""
        try:
            data = json.loads(Path(path).read_text())
        except FileNotFoundError:
            raise ConfigError(field, str(path),
                              "allowed: an existing policy file (graspsim train writes one)") from None
        except (OSError, ValueError) as exc:
            raise ConfigError(field, str(path), f"allowed: a JSON policy file ({exc})") from None
        if not isinstance(data, dict) or data.get("format") != FORMAT:
            raise ConfigError(field, str(path), f"allowed: a file of format {FORMAT!r}")
        if data.get("version") != VERSION or data.get("kind") != "linear":
            raise ConfigError(f"{field} version", (data.get("version"), data.get("kind")),
                              f"allowed: version {VERSION}, kind 'linear'")
        layout = ObservationLayout.from_dict(data.get("layout"), f"{field} layout")
        if data.get("signature") != layout.signature():
            raise ConfigError(f"{field} signature", data.get("signature"),
                              f"allowed: {layout.signature()}, the signature of the file's layout "
                              "(the weights were made for another observation layout)")
        return cls(layout, data.get("weights", []), data.get("bias", 0.0), dict(data.get("metadata") or {}))


@register_jitable
def linear_action(theta, obs, peak):
    """u = peak clip(w . o + b, -1, 1) [N], theta = (w, b)."""
    n = obs.shape[0]
    z = theta[n]
    for i in range(n):
        z += theta[i] * obs[i]
    return peak * min(max(z, -1.0), 1.0)


@register_jitable
def linear_policy_law(params, state, row, y1, y2):
    """``LINEAR_POLICY``: at every M-th sample the observation and u; the held u otherwise.

    params = a packed :class:`~graspsim.controllers.core.lawparams.LinearPolicyParams`;
    state = (samples since the last action, held u, last command, observation work (n_obs));
    row = the sample's row of :func:`~graspsim.controllers.policy.observation.reference_rows`.
    """
    at = LINEAR_POLICY_AT
    if state[0] == 0.0:
        n = int(params[at.n_obs])
        obs = state[3:3 + n]
        fill_observation(obs, row, y1, y2, state[2], params[at.sx], params[at.sv], params[at.su])
        u = linear_action(params[at.weights:], obs, params[at.peak])
        state[1] = u
        state[2] = u
    state[0] += 1.0
    if state[0] >= params[at.steps]:
        state[0] = 0.0
    return state[1]


def initial_state(layout: ObservationLayout) -> np.ndarray:
    """The law's state at the start of a run (acts at sample 0, last command 0)."""
    return np.zeros(3 + layout.size)
