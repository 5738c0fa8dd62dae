"""What every tissue model provides, and the validation its parameters share.

A tissue model is one module under :mod:`graspsim.tissues` that defines

* a frozen parameter record (a subclass of :class:`TissueRecord`): one field per
  parameter, each with its unit in a docstring, validated in ``__post_init__``
  (a bad value raises :class:`graspsim.errors.ConfigError` naming the field, the
  value and what is allowed), defaults with their source;
* ``force(p, v, z, prm)``: the force [N] the tissue pushes back on the jaw with, at
  jaw position ``p`` [m] (penetration, > 0 into the tissue), jaw velocity ``v``
  [m/s] and internal states ``z``: ``len(z) == n_internal`` and ``z[i]`` (a numpy array of
  rows, a tuple in compiled code, a list of symbols in CasADi), so a model loops over
  ``range(len(z))``: in compiled code that count is a constant and the loop unrolls;
* ``internal_rate(i, p, v, z, prm)``: dz_i/dt, the rate of internal state ``i``;
* ``MODEL``, the :class:`TissueModel` entry that the registry
  (:mod:`graspsim.tissues`) collects.

``prm`` is the record's packed float64 vector (:meth:`TissueRecord.packed`). The
two functions are scalar ``register_jitable`` functions written with ``np.exp``,
``abs`` and ``**`` only, so the one source serves numpy (floats and arrays), numba
(compiled into the loop) and CasADi (evaluated on ``SX`` symbols), as
:mod:`graspsim.tissues.exponential` does for the paper's law.

The plant state is ``x = (p, v, z_1, ..., z_n)``; the jaw obeys Eq. 1 with the
tissue force in place of the exponential:

    m v' = u - d v - F(p, v, z)                                       (Eq. 1-3)
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, fields
from typing import Any, ClassVar

import numpy as np
from numba.extending import register_jitable

from graspsim.errors import ConfigError


@register_jitable(inline="always")
def jaw_acceleration(v, u, force, mass, damping):
    """v' in [m/s^2] of the jaw (Eq. 1-3) under actuator force ``u`` and tissue force ``force`` [N].

    Times 1/m rather than divided by m: the reciprocal is hoisted out of compiled loops (as MuJoCo
    does with its inverse mass diagonal). The paper's plant is this under its law
    (:func:`graspsim.tissues.exponential.acceleration`), so every model's plant shares the jaw's row.
    """
    return (u - damping * v - force) * (1.0 / mass)


class TissueRecord:
    """Base of the frozen parameter records; subclasses are ``@dataclass(frozen=True)``."""

    model: ClassVar[str] = ""
    """Registry name of the model these parameters belong to."""

    @property
    def n_internal(self) -> int:
        """Number of internal tissue states z (the plant has 2 + n_internal states)."""
        return 0

    def packed(self) -> np.ndarray:
        """The parameters as the contiguous float64 vector ``prm`` of the scalar functions."""
        raise NotImplementedError

    def to_dict(self) -> dict[str, Any]:
        """``{"model": name, field: value, ...}``, to record next to a result (tuples as lists)."""
        out: dict[str, Any] = {"model": self.model}
        for f in fields(self):  # type: ignore[arg-type]
            val = getattr(self, f.name)
            out[f.name] = list(val) if isinstance(val, tuple) else val
        return out

    def rest_state(self, p0: float = 0.0) -> np.ndarray:
        """The plant state at rest at ``p0`` [m]: (p0, 0, internal states at rest there)."""
        return np.concatenate([[float(p0), 0.0], np.zeros(self.n_internal)])


@dataclass(frozen=True)
class TissueModel:
    """A registry entry: the name, the parameter record and the two scalar laws of one model."""

    name: str
    """Registry name (``--tissue NAME``)."""
    params: type
    """The frozen parameter record (a :class:`TissueRecord` dataclass)."""
    force: Callable
    """``force(p, v, z, prm) -> F`` [N], a ``register_jitable`` scalar function."""
    internal_rate: Callable
    """``internal_rate(i, p, v, z, prm) -> dz_i/dt``, a ``register_jitable`` scalar function."""
    summary: str
    """One line: the law and where it comes from."""

    def parameter_names(self) -> tuple[str, ...]:
        """The names of the model's parameters, in the record's order."""
        return tuple(f.name for f in fields(self.params))

    def defaults(self) -> TissueRecord:
        """The record with every parameter at its documented default."""
        return self.params()

    def make(self, **values: Any) -> TissueRecord:
        """The record with ``values`` in place of the defaults; refuses a parameter it does not have."""
        allowed = self.parameter_names()
        for key in values:
            if key not in allowed:
                raise ConfigError(
                    f"tissue.{self.name}",
                    key,
                    f"allowed: a parameter of {self.name}: " + ", ".join(allowed),
                )
        return self.params(**values)


# ----------------------------------------------------------------------------- validation


def _is_number(value: object) -> bool:
    return isinstance(value, (int, float, np.floating, np.integer)) and not isinstance(value, bool)


def check_number(model: str, name: str, value: object, *, low: float, strict: bool) -> float:
    """``value`` as a float if it is a finite number > ``low`` (``strict``) or >= ``low``."""
    ok = _is_number(value) and math.isfinite(float(value))  # type: ignore[arg-type]
    if ok:
        v = float(value)  # type: ignore[arg-type]
        ok = v > low if strict else v >= low
    if not ok:
        rel = ">" if strict else ">="
        raise ConfigError(
            f"tissue.{model}.{name}", value, f"allowed: a finite number {rel} {low:g}"
        )
    return float(value)  # type: ignore[arg-type]


def check_series(
    model: str, name: str, value: object, *, low: float, strict: bool
) -> tuple[float, ...]:
    """``value`` as a non-empty tuple of floats, each checked by :func:`check_number`."""
    if _is_number(value):
        value = (value,)
    if not isinstance(value, (tuple, list, np.ndarray)) or len(value) == 0:
        raise ConfigError(f"tissue.{model}.{name}", value, "allowed: a non-empty list of numbers")
    return tuple(
        check_number(model, f"{name}[{i}]", v, low=low, strict=strict) for i, v in enumerate(value)
    )


def set_field(record: object, name: str, value: object) -> None:
    """Assign a normalised value to a field of a frozen dataclass (in ``__post_init__``)."""
    object.__setattr__(record, name, value)
