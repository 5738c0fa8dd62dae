"""The grammar of the command line's values, written once and used by every command.

Values: lists and grids
-----------------------
Every option that takes several numbers (noise levels, model-error scales, relaxation
fractions, horizons) reads one of three forms:

``a,b,c``
    the values as written, e.g. ``--input-noise 0,1,5``;
``START:STOP:COUNT``
    COUNT values from START to STOP inclusive, evenly spaced on the axis's scale: linear for
    noise levels, fractions and times (``0:10:6`` is 0, 2, 4, 6, 8, 10), logarithmic for
    scales (``0.33:3:9``); ``COUNT = 1`` needs ``START = STOP``;
``x``
    one number.

Each axis (:class:`Axis`) adds its range and the precision to which values are rounded before
they enter a run's configuration: noise levels in [0, 100] % of full scale, to 9 decimals;
scales > 0, fractions in [0, 1) and times > 0 s, to 9 significant digits. The values must be
distinct. :func:`parse_values` reads every form for every axis; an option that runs one
condition (``graspsim run --input-noise``) takes exactly one value (:func:`parse_one`).

Controllers: spec lists
-----------------------
A controller spec is ``NAME`` or ``NAME@KEY=VALUE@KEY=VALUE...``: the registry name (or an
import path ``package.module:ClassName``, :mod:`graspsim.controllers.core.plugins`), then
options of its constructor (``mpc@applied_horizon=0.01``). Two keys are reserved:
``@label=TEXT`` names the spec in tables (default: the text as written), and
``@model=truth`` gives the controller the plant's tissue instead of the scenario's model (a
known-model baseline; ``@model=belief`` is the default). A spec list, as ``--controllers``
takes it in every command, separates specs by commas; commas inside brackets belong to a
value::

    --controllers "mpc,mpc@model=truth,fldb@settling_time=0.2,mpc@terminal_weights=[1,0.1]"

:func:`parse_controllers` reads a list, :func:`parse_spec` one spec.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Callable, Iterable, Mapping, Sequence

import numpy as np

from graspsim.errors import ConfigError
from graspsim.experiments.specs import MODEL, MODEL_BELIEF, MODELS, ControllerSpec, check_controllers
from graspsim.noise import MAX_NOISE_PCT

FORMS = "a comma list (a,b,c), START:STOP:COUNT, or one number"
"""The forms of a value list, for error messages."""


@dataclass(frozen=True)
class Axis:
    """What the values of one kind of option may be."""

    what: str
    """Name of the values in messages: ``"noise levels"``."""
    spacing: str
    """``"linear"`` or ``"log"``: how ``START:STOP:COUNT`` spaces its values."""
    valid: Callable[[np.ndarray], np.ndarray]
    """Elementwise predicate of an allowed value."""
    domain: str
    """The allowed values in words: ``"in [0, 100] % of full scale"``."""
    example: str
    """A grid of this axis: ``"0:10:11"``."""
    decimals: int | None = None
    """Round each value to this many decimals; None: to :attr:`digits` significant digits."""
    digits: int = 9
    """Significant digits kept when :attr:`decimals` is None."""

    def round(self, value: float) -> float:
        if self.decimals is not None:
            return round(float(value), self.decimals)
        return float(f"{value:.{self.digits}g}")


NOISE_LEVELS = Axis("noise levels", "linear", lambda v: (v >= 0) & (v <= MAX_NOISE_PCT),
                    f"in [0, {MAX_NOISE_PCT:g}] % of full scale", "0:10:11", decimals=9)
"""Noise standard deviations in [%] of full scale (peak force, maximum position)."""
SCALES = Axis("scales", "log", lambda v: v > 0, "> 0", "0.33:3:9")
"""Ratios of a true parameter over the model's."""
FRACTIONS = Axis("fractions", "linear", lambda v: (v >= 0) & (v < 1), "in [0, 1)", "0:0.8:7")
"""Fractions such as the relaxed part of a QLV tissue."""
TIMES = Axis("times", "linear", lambda v: v > 0, "> 0 s", "0.5:2:4")
"""Durations in [s], such as MPC's horizons."""


def _grid(text: str, axis: Axis) -> np.ndarray:
    parts = text.split(":")
    if len(parts) != 3:
        raise ValueError
    lo, hi, n = float(parts[0]), float(parts[1]), int(parts[2])
    if not (math.isfinite(lo) and math.isfinite(hi)) or hi < lo or n < 1 or (n == 1 and lo != hi):
        raise ValueError
    if n == 1:
        return np.array([lo])
    if axis.spacing == "log":
        if lo <= 0:
            raise ValueError
        return np.geomspace(lo, hi, n)
    return np.linspace(lo, hi, n)


def parse_values(text: str, field: str, axis: Axis) -> tuple[float, ...]:
    """The values of ``text`` in any form of the module docstring, checked against ``axis``.

    Raises:
        ConfigError: naming ``field``, the text and the allowed forms or range.
    """
    text = str(text).strip()
    try:
        values = _grid(text, axis) if ":" in text else np.array([float(p) for p in text.split(",") if p.strip()])
    except ValueError:
        raise ConfigError(field, text, f"allowed: {FORMS} (e.g. {axis.example}; {axis.spacing} grid)") from None
    if values.size == 0 or not np.all(np.isfinite(values)) or not np.all(axis.valid(values)):
        raise ConfigError(field, text, f"allowed: {axis.what} {axis.domain}, as {FORMS}")
    out = tuple(dict.fromkeys(axis.round(v) for v in values))
    if len(out) != values.size:
        raise ConfigError(field, text, f"allowed: distinct {axis.what}")
    return out


def parse_one(text: str, field: str, axis: Axis) -> float:
    """The single value of ``text`` (an option of a command that runs one condition)."""
    values = parse_values(text, field, axis)
    if len(values) != 1:
        raise ConfigError(field, str(text), f"allowed: one of the {axis.what} {axis.domain} (this command "
                                            "runs one condition)")
    return values[0]


def parse_levels(text: str, field: str) -> tuple[float, ...]:
    """Noise levels in [%] of full scale (:data:`NOISE_LEVELS`)."""
    return parse_values(text, field, NOISE_LEVELS)


def parse_scales(text: str, field: str) -> tuple[float, ...]:
    """Scales, true over model (:data:`SCALES`, log-spaced grids)."""
    return parse_values(text, field, SCALES)


def parse_fractions(text: str, field: str) -> tuple[float, ...]:
    """Fractions in [0, 1) (:data:`FRACTIONS`)."""
    return parse_values(text, field, FRACTIONS)


# -- controller specs ------------------------------------------------------------------


def split_specs(text: str) -> list[str]:
    """``"pid,mpc@terminal_weights=[1,2]"`` -> ``["pid", "mpc@terminal_weights=[1,2]"]``: commas inside
    brackets belong to a value."""
    parts, depth, cur = [], 0, []
    for ch in text:
        if ch in "[(":
            depth += 1
        elif ch in "])":
            depth = max(0, depth - 1)
        if ch == "," and depth == 0:
            parts.append("".join(cur))
            cur = []
        else:
            cur.append(ch)
    parts.append("".join(cur))
    return [p.strip() for p in parts if p.strip()]


def parse_spec(text: str, *, base: Mapping[str, Mapping[str, Any]] | None = None,
               extra: Mapping[str, str] | None = None, field: str = "--controllers") -> ControllerSpec:
    """One controller spec: ``NAME`` or ``NAME@KEY=VALUE@KEY=VALUE...`` (``@label=TEXT`` names it).

    The options are, in increasing priority: ``base[NAME]`` (typed, already validated: the
    ``[controller.NAME]`` table of ``--config``), the ``@KEY=VALUE`` pairs, then ``extra``
    (``--set KEY=VALUE`` texts). Values are parsed to the constructor's types and the controller
    is built once (:func:`graspsim.controllers.core.options.parse`). The label is ``label=``'s, else
    the text as written (``mpc@applied_horizon=0.01``), else the name.
    """
    from graspsim.controllers.core.base import controller_class
    from graspsim.controllers.core.options import LABEL, parse

    text = text.strip()
    name, *pairs = [p.strip() for p in text.split("@")]
    controller_class(name, field)  # a built-in, an entry point, or an import path that imports
    label = ""
    model = MODEL_BELIEF
    raw: dict[str, str] = {}
    for pair in pairs:
        key, eq, value = pair.partition("=")
        key = key.strip()
        if not eq or not key:
            raise ConfigError(f"{field} {text}", pair, "allowed: NAME@KEY=VALUE[@KEY=VALUE...]")
        if key == LABEL:
            if not value.strip():
                raise ConfigError(f"{field} {text}", pair, "allowed: a non-empty label")
            label = value.strip()
        elif key == MODEL:
            model = value.strip()
            if model not in MODELS:
                raise ConfigError(f"{field} {text}", pair, "allowed: " + " or ".join(f"{MODEL}={m}" for m in MODELS))
        else:
            raw[key] = value
    opts = dict(base.get(name, {})) if base else {}
    if raw:
        opts.update(parse(name, raw, where=f"{field} {text}", text=True, build=False))
    if extra:
        opts.update(parse(name, dict(extra), where="--set", text=True, build=False))
    # the merged set, built once: range checks that span sources (t_a <= t_p) see it whole
    opts = parse(name, opts, where=f"{field} {text}" + (" with --set" if extra else ""), text=False)
    if not label:
        label = text if pairs and (raw or model != MODEL_BELIEF) else name
    return ControllerSpec(name, tuple(opts.items()), label, model)


def parse_controllers(text: str | Sequence[str] | None, default: Iterable[str], *,
                      base: Mapping[str, Mapping[str, Any]] | None = None) -> tuple[ControllerSpec, ...]:
    """``"pid,fldb,mpc@applied_horizon=0.01"`` (or a list of such) as specs; None gives ``default``.

    Each item is a :func:`parse_spec`; ``base`` holds the ``[controller.NAME]`` options of
    ``--config``, applied to every spec of that name.
    """
    if text is None:
        names = list(default)
    elif isinstance(text, str):
        names = split_specs(text)
    else:
        names = [n for part in text for n in split_specs(part)]
    if not names:
        raise ConfigError("--controllers", text, "allowed: a comma-separated list of controller names")
    specs = tuple(parse_spec(n, base=base) for n in dict.fromkeys(names))
    check_controllers(specs)
    return specs
