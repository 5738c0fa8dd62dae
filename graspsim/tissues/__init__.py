"""The library of tissue models, one module each, collected into one registry by name.

============== ======================================= ========== ==========================
name           force on the jaw [N]                    internal   module
============== ======================================= ========== ==========================
exponential    alpha (exp(beta p) - 1)  (Eq. 1-2)      0          :mod:`.exponential`
kelvin-voigt   k p + c p'                              0          :mod:`.kelvin_voigt`
hunt-crossley  max(p, 0)^n (k + lam p')                0          :mod:`.hunt_crossley`
qlv            g_inf F_e(p) + sum g_i z_i  (Fung)      len(tau)   :mod:`.qlv`
============== ======================================= ========== ==========================

Like dm_control's suite, the table is built from the modules themselves: each defines a
``MODEL`` (:class:`~graspsim.tissues.base.TissueModel`); adding a model is one module
and one line in ``_MODULES`` (or :func:`register` at run time). The plant state is
``x = (p, v, z_1..z_n)``; :mod:`graspsim.tissues.dynamics` integrates any model.

    >>> from graspsim import tissues
    >>> tissues.make("qlv", tau=(1.0, 10.0)).n_internal
    2
"""

from __future__ import annotations

from typing import Any

from graspsim.errors import ConfigError
from graspsim.tissues import exponential, hunt_crossley, kelvin_voigt, qlv
from graspsim.tissues.base import TissueModel, TissueRecord

_MODULES = (exponential, kelvin_voigt, hunt_crossley, qlv)

MODELS: dict[str, TissueModel] = {m.MODEL.name: m.MODEL for m in _MODULES}
"""Every registered model by name; ``exponential`` (the paper's) is the default."""

DEFAULT = exponential.NAME

__all__ = [
    "DEFAULT",
    "MODELS",
    "TissueModel",
    "TissueRecord",
    "get",
    "make",
    "model_of",
    "names",
    "register",
]


def names() -> tuple[str, ...]:
    """The registered model names, in registration order."""
    return tuple(MODELS)


def get(name: str) -> TissueModel:
    """The model registered as ``name``; an unknown name is a ConfigError listing the known ones."""
    try:
        return MODELS[name]
    except (KeyError, TypeError):
        raise ConfigError("tissue", name, "allowed: one of " + ", ".join(MODELS)) from None


def make(name: str = DEFAULT, **params: Any) -> TissueRecord:
    """The validated parameter record of model ``name`` with ``params`` over its defaults."""
    return get(name).make(**params)


def model_of(record: TissueRecord) -> TissueModel:
    """The registry entry a parameter record belongs to."""
    model = get(getattr(record, "model", None))  # type: ignore[arg-type]
    if not isinstance(record, model.params):
        raise ConfigError("tissue", type(record).__name__, f"allowed: a {model.params.__name__}")
    return model


def register(model: TissueModel) -> TissueModel:
    """Add a model at run time (an extension); refuses a name that is taken."""
    if model.name in MODELS:
        raise ConfigError(
            "tissue", model.name, "allowed: a name not yet registered: not " + ", ".join(MODELS)
        )
    if getattr(model.params, "model", None) != model.name:
        raise ConfigError(
            f"tissue.{model.name}",
            getattr(model.params, "model", None),
            f"allowed: a parameter record whose model is {model.name!r}",
        )
    MODELS[model.name] = model
    return model
