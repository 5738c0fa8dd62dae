"""``policy``: a policy from observation to force as a controller.

Two kinds of policy, one observation (:mod:`graspsim.controllers.policy.observation`, the
Gymnasium environment's):

* ``policy@path=FILE``: a saved linear policy (:mod:`graspsim.controllers.policy.linear`, the
  file that ``graspsim train`` writes). It runs on the compiled loop as the law
  ``LINEAR_POLICY``, no Python per sample: a 20-s grasp costs what a PID's does.
* ``policy@function=package.module:name``: any callable ``f(obs) -> force [N]`` (a float, or an
  array of one value), e.g. a wrapped Stable-Baselines3 model. It is called from Python once per
  control period (20,000 calls per 20-s grasp at 1 ms); the force is held in between on the
  compiled loop. Its layout is the options ``preview``, ``control_period`` and ``normalize``.

A file's layout is its own; giving ``preview``, ``control_period`` or ``normalize`` with a file
is refused unless they equal the file's.
"""

from __future__ import annotations

import hashlib
from typing import Any

import numpy as np

from graspsim.controllers.core import laws
from graspsim.controllers.core.base import CompiledLaw, Controller, register
from graspsim.controllers.core.lawparams import TableParams
from graspsim.controllers.core.plugins import import_object, source_digest
from graspsim.controllers.policy.linear import LinearPolicy, initial_state, linear_policy_law
from graspsim.controllers.policy.observation import ObservationLayout, fill_observation, reference_rows, scales
from graspsim.errors import ConfigError

FUNCTION_PATH = "package.module:function"


def action_value(action, field: str = "action") -> float:
    """The force of an action: a number or an array of exactly one value; ConfigError otherwise."""
    a = np.asarray(action, dtype=float) if not isinstance(action, (int, float)) else np.float64(action)
    if a.size != 1 or a.ndim > 1:
        raise ConfigError(field, list(np.shape(a)), "allowed: one force [N]: a number or an array of shape (1,)")
    return float(a.reshape(-1)[0])


@register("policy")
class PolicyController(Controller):
    """A policy from observation to force, held over each control period.

    Args:
        path: a policy file (:mod:`graspsim.controllers.policy.linear`), or None.
        function: an import path ``package.module:function`` of a callable obs -> force [N], or None.
        preview: P of the observation (a callable's; a file's own by default).
        control_period: seconds between actions [s] (a callable's; a file's own by default).
        normalize: unit-scaled observation (a callable's; a file's own by default).
    """

    has_compiled = True
    requires_options = True

    def __init__(self, *, path: str | None = None, function: str | None = None, preview: int | None = None,
                 control_period: float | None = None, normalize: bool | None = None) -> None:
        if (path is None) == (function is None):
            raise ConfigError("policy", {"path": path, "function": function},
                              "allowed: exactly one of path=FILE (a policy file) or "
                              f"function={FUNCTION_PATH} (a callable obs -> force)")
        given = {k: v for k, v in (("preview", preview), ("control_period", control_period),
                                   ("normalize", normalize)) if v is not None}
        self.path, self.function = path, function
        if path is not None:
            self.linear: LinearPolicy | None = LinearPolicy.load(path)
            own = self.linear.layout.as_dict()
            for key, value in given.items():
                if value != own[key]:
                    raise ConfigError(key, value, f"allowed: {own[key]!r}, the policy file's own (its layout)")
            self.layout = self.linear.layout
            self._fn = None
        else:
            self.linear = None
            self._fn = import_object(function, "function", FUNCTION_PATH)
            if not callable(self._fn):
                raise ConfigError("function", function, f"allowed: an import path {FUNCTION_PATH} of a callable")
            self.layout = ObservationLayout(**given) if given else ObservationLayout()

    @classmethod
    def of(cls, policy: LinearPolicy) -> "PolicyController":
        """The controller of a linear policy in memory (training runs it without a file)."""
        if not isinstance(policy, LinearPolicy):
            raise ConfigError("policy", type(policy).__name__, "allowed: a LinearPolicy")
        self = cls.__new__(cls)
        self.path, self.function, self.linear, self.layout, self._fn = "<memory>", None, policy, policy.layout, None
        return self

    @classmethod
    def identity_inputs(cls, options: dict) -> dict:
        """Digests of what the options point at (the file's bytes, the callable's module), so that a
        result store never reuses the runs of a retrained policy saved under the same name."""
        out = {}
        if options.get("path") is not None:
            try:
                with open(options["path"], "rb") as fh:
                    out["path"] = hashlib.sha256(fh.read()).hexdigest()[:16]
            except OSError:
                out["path"] = ""
        if options.get("function") is not None:
            try:
                out["function"] = source_digest(import_object(options["function"], "function", FUNCTION_PATH))
            except ConfigError:
                out["function"] = ""
        return out

    def check(self, scenario) -> None:
        self.layout.check(scenario)

    def reset(self, scenario) -> None:
        self.check(scenario)
        self._m = self.layout.steps(scenario)
        self._n = scenario.n_samples
        self._rows = reference_rows(self.layout, scenario)
        self._peak = float(scenario.tissue.peak_force)
        self._scales = scales(self.layout, scenario)
        self._obs = np.zeros(self.layout.size)
        self._u = 0.0  # the held command (the last one)
        self._calls = 0
        if self.linear is not None:
            self._params = self.linear.law_params(scenario)
            self._packed = self._params.pack()
            self._state = initial_state(self.layout)
        else:
            self._table = np.zeros((self._n, 1))
            self._empty = np.zeros(1)

    # ------------------------------------------------------------------ a callable
    def _call(self, k: int, y) -> float:
        fill_observation(self._obs, self._rows[k], float(y[0]), float(y[1]), self._u, *self._scales)
        u = action_value(self._fn(self._obs.copy()), f"{self.function} result")
        self._u = min(max(u, -self._peak), self._peak)  # the command, as the environment clips an action
        self._calls += 1
        return self._u

    def act(self, k: int, t: float, y) -> float:
        if self.linear is not None:
            return linear_policy_law(self._packed, self._state, self._rows[k], float(y[0]), float(y[1]))
        if k % self._m == 0:
            self._call(k, y)
        return self._u

    def compiled(self, k: int, t: float, y) -> CompiledLaw:
        if self.linear is not None:
            return CompiledLaw(laws.LINEAR_POLICY, self._params, self._state, self._rows, self._n)
        u = self._call(k, y)
        k1 = min(k + self._m, self._n)
        self._table[k:k1, 0] = u
        return CompiledLaw(laws.TABLE, TableParams(), self._empty, self._table, k1)

    def info(self) -> dict[str, Any]:
        out = {"name": self.name, "layout": self.layout.as_dict(), "signature": self.layout.signature()}
        if self.linear is not None:
            out.update(path=str(self.path), kind="linear", metadata=self.linear.metadata)
        else:
            out.update(function=self.function, calls=self._calls)
        return out
