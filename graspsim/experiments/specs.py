"""Controller specs: a registry name, its constructor options, a label, and whose tissue it models.

The text form of a spec (``mpc@applied_horizon=0.01@label=fast``) is parsed by
:mod:`graspsim.experiments.grammar`; this module holds the record and its checks.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Sequence

from graspsim.errors import ConfigError
from graspsim.presets import Scenario

MODEL = "model"
"""The reserved ``--controllers`` key choosing the controller's model: ``NAME@model=truth``."""
MODEL_BELIEF, MODEL_TRUTH = "belief", "truth"
MODELS = (MODEL_BELIEF, MODEL_TRUTH)


@dataclass(frozen=True)
class ControllerSpec:
    """A controller by registry name, with constructor options and a label for tables."""

    name: str
    """Registry name (:func:`graspsim.controllers.make`)."""
    options: tuple[tuple[str, Any], ...] = ()
    """Constructor keyword options, as sorted (name, value) pairs of JSON values."""
    label: str = ""
    """Name in tables and figures; default the registry name, with its options as in
    ``--controllers``: ``pid@kp=500``."""
    model: str = MODEL_BELIEF
    """Whose tissue the controller models: ``"belief"``, the scenario's model (``--model-*``), or
    ``"truth"``, the plant's (a known-model baseline: ``mpc@model=truth``)."""

    def __post_init__(self) -> None:
        object.__setattr__(self, "options", tuple(sorted((str(k), v) for k, v in self.options)))
        if self.model not in MODELS:
            raise ConfigError(f"{self.name}@{MODEL}", self.model, "allowed: " + " or ".join(MODELS))
        if not self.label:
            from graspsim.controllers.core.options import format_value

            label = self.name + "".join(f"@{k}={format_value(v)}" for k, v in self.options)
            object.__setattr__(self, "label", label + (f"@{MODEL}={self.model}" if self.knows_truth else ""))

    @property
    def knows_truth(self) -> bool:
        return self.model == MODEL_TRUTH

    def scenario_for(self, scenario: Scenario) -> Scenario:
        """The scenario this controller runs: ``scenario``, with the truth as its model if it knows it."""
        return scenario.with_known_model() if self.knows_truth else scenario

    @classmethod
    def of(cls, name: str, *, label: str = "", **options: Any) -> "ControllerSpec":
        return cls(name, tuple(options.items()), label)

    def make(self):
        """The controller; with ``@model=truth``, a learner's known-model twin
        (:meth:`~graspsim.controllers.core.base.Controller.known_model_twin`)."""
        from graspsim.controllers import make

        controller = make(self.name, **dict(self.options))
        twin = controller.known_model_twin() if self.knows_truth else None
        return controller if twin is None else twin

    def as_dict(self) -> dict[str, Any]:
        return {"name": self.name, "options": dict(self.options), "label": self.label,
                **({"model": self.model} if self.knows_truth else {})}

    def identity(self) -> dict[str, Any]:
        """What determines the numbers (the label does not): for an external controller also the
        digest of its module's source, so that an edited controller is another configuration."""
        out = {"name": self.name, "options": dict(self.options)}
        from graspsim.controllers.core.base import controller_class, is_builtin

        if not is_builtin(self.name):
            from graspsim.controllers.core.plugins import source_digest

            out["source"] = source_digest(controller_class(self.name))
        inputs = getattr(controller_class(self.name), "identity_inputs", None)
        if inputs is not None:  # what its options point at (a policy file's bytes)
            out["inputs"] = inputs(dict(self.options))
        if self.knows_truth:  # a belief run's key has no model entry
            out["model"] = self.model
        return out


def check_controllers(specs: Sequence[ControllerSpec], field: str = "--controllers",
                      scenario: Scenario | None = None) -> None:
    """Refuse a controller the registry does not have, or (given ``scenario``) options that do not fit it.

    With ``scenario``, each spec is built and asked :meth:`Controller.check` (e.g. a control
    interval that is not a whole multiple of the sample period), so a sweep refuses it
    before any run instead of failing in a worker.
    """
    from graspsim.controllers.core.base import controller_class

    for s in specs:
        controller_class(s.name, field)  # a built-in, an entry point, or an import path that imports
    if scenario is not None:
        for s in specs:
            try:
                s.make().check(s.scenario_for(scenario))
            except ConfigError as exc:
                raise ConfigError(f"{field} {s.label}: {exc.field}", exc.value, exc.allowed) from None


