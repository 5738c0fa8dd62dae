"""Every controller's options, derived from its constructor: names, types, defaults, parsing.

The options of a controller are the keyword parameters of its class's ``__init__``,
typed by their annotations; nothing here lists them by hand, so a parameter added
to a constructor is an option at once. A parameter whose type is a dataclass
(e.g. MPC's ``ekf: EKFSettings``, PID's ``gains: PIDGains``) is reached field by
field under a dotted name, ``ekf.position_std``; a field whose name is also a flat
keyword of the same constructor (PID's ``kp`` beside ``gains.kp``) is offered under
the flat name only.

Values come as text (``--set KEY=VALUE``, ``--controllers mpc@KEY=VALUE``) or as
typed TOML values (``[controller.NAME]`` tables, whose sub-tables are dotted names).
:func:`parse` turns them into the annotated types (a number, an integer, true/false,
a string, ``none`` for an optional value, a comma list for a tuple) and then builds
the controller once, so the constructor's own range checks (``require_positive``...)
refuse a bad value before any run. Every refusal is a :class:`~graspsim.errors.ConfigError`
naming where the option came from, the option, the value and what is allowed.

:func:`constructor_kwargs` turns the flat dotted options back into constructor
keywords (dataclass fields replaced on the constructor's default), which is what
:func:`graspsim.controllers.make` does with dotted names.
"""

from __future__ import annotations

import dataclasses
import inspect
import json
import math
import types
import typing
from dataclasses import dataclass
from typing import Any, Mapping

from graspsim.errors import ConfigError

LABEL = "label"
"""Reserved key of a variant spec (``mpc@label=fast@...``): the name in tables, not an option."""

_NONE_WORDS = ("none", "null")
_TRUE_WORDS = ("true", "yes", "on", "1")
_FALSE_WORDS = ("false", "no", "off", "0")


@dataclass(frozen=True)
class Option:
    """One settable option of a controller."""

    key: str
    """Dotted name: ``applied_horizon``, ``ekf.position_std``."""
    type: Any
    """The resolved annotation of the leaf (``float``, ``float | None``, ``tuple[float, float]``...)."""
    default: Any
    """The constructor's default (for a dataclass field: the field of the default instance)."""

    def describe(self) -> str:
        """What values are allowed, in words (``"a finite number or none"``)."""
        return _describe(self.type)

    def coerce(self, value: Any, *, text: bool) -> Any:
        """``value`` as this option's type; ``text``: parse it from a string. Raises ValueError."""
        return _coerce(self.type, value, text)


def _optional(tp) -> tuple[Any, bool]:
    """(inner type, True) for ``X | None``; (tp, False) otherwise."""
    origin = typing.get_origin(tp)
    if origin in (typing.Union, types.UnionType):
        args = [a for a in typing.get_args(tp) if a is not type(None)]
        if len(args) == 1 and len(typing.get_args(tp)) == 2:
            return args[0], True
    return tp, False


def _is_dataclass_type(tp) -> bool:
    return isinstance(tp, type) and dataclasses.is_dataclass(tp)


def _hints(obj) -> dict[str, Any]:
    try:
        return typing.get_type_hints(obj)
    except Exception:  # an annotation that cannot be resolved: treat as untyped
        return {}


def _params(cls) -> list[tuple[str, Any, Any]]:
    """(name, annotation, default) of each keyword parameter of ``cls.__init__``."""
    sig = inspect.signature(cls.__init__)
    hints = _hints(cls.__init__)
    out = []
    for name, p in sig.parameters.items():
        if name == "self" or p.kind in (p.VAR_POSITIONAL, p.VAR_KEYWORD):
            continue
        default = None if p.default is inspect.Parameter.empty else p.default
        out.append((name, hints.get(name, Any), default))
    return out


def _expand(prefix: str, tp, default, flat: set[str], out: dict[str, Option]) -> None:
    inner, _ = _optional(tp)
    if _is_dataclass_type(inner):
        base = default if isinstance(default, inner) else _default_instance(inner)
        hints = _hints(inner)
        for f in dataclasses.fields(inner):
            if not f.init or ("." not in prefix and f.name in flat):
                continue  # offered under the constructor's flat keyword of the same name
            _expand(f"{prefix}.{f.name}", hints.get(f.name, Any),
                    getattr(base, f.name) if base is not None else None, flat, out)
        return
    out[prefix] = Option(prefix, tp, default)


def _default_instance(cls):
    try:
        return cls()
    except Exception:  # a dataclass without defaults for every field
        return None


def options_of(cls) -> dict[str, Option]:
    """Every option of controller class ``cls``, by dotted name, in the constructor's order."""
    params = _params(cls)
    flat = {name for name, tp, _ in params if not _is_dataclass_type(_optional(tp)[0])}
    # a flat keyword that stands for a field of a dataclass parameter (PID's kp for gains.kp,
    # default None = "the dataclass's") takes that field's type and default
    fields_of: dict[str, tuple[Any, Any]] = {}
    for name, tp, default in params:
        inner, _ = _optional(tp)
        if _is_dataclass_type(inner):
            base = default if isinstance(default, inner) else _default_instance(inner)
            hints = _hints(inner)
            for f in dataclasses.fields(inner):
                if f.init:
                    fields_of.setdefault(f.name, (hints.get(f.name, Any), getattr(base, f.name, None)))
    out: dict[str, Option] = {}
    for name, tp, default in params:
        if default is None and name in flat and name in fields_of:
            tp, default = fields_of[name]
        _expand(name, tp, default, flat, out)
    return out


def controller_options(name: str) -> dict[str, Option]:
    """Every option of the registered controller ``name`` (see :func:`options_of`)."""
    from graspsim.controllers.core.base import controller_class

    return options_of(controller_class(name))


# -- values ----------------------------------------------------------------------------


def _describe(tp) -> str:
    inner, optional = _optional(tp)
    if _is_dataclass_type(inner):
        text = f"a {inner.__name__}"
    elif inner is bool:
        text = "true or false"
    elif inner is int:
        text = "an integer"
    elif inner is float:
        text = "a finite number"
    elif inner is str:
        text = "a string"
    elif typing.get_origin(inner) is tuple:
        args = typing.get_args(inner)
        if len(args) == 2 and args[1] is Ellipsis:
            text = f"a comma list of {_describe(args[0]).removeprefix('a ').removeprefix('an ')}s"
        elif len(set(args)) == 1:
            text = f"{len(args)} comma-separated values, each {_describe(args[0])}"
        else:
            text = f"{len(args)} comma-separated values (" + ", ".join(_describe(a) for a in args) + ")"
    else:
        text = "a value"
    return text + (" or none" if optional else "")


def _coerce(tp, value, text: bool):
    inner, optional = _optional(tp)
    if optional and (value is None or (isinstance(value, str) and value.strip().lower() in _NONE_WORDS)):
        return None
    if inner is bool:
        if text or isinstance(value, str):
            word = str(value).strip().lower()
            if word in _TRUE_WORDS:
                return True
            if word in _FALSE_WORDS:
                return False
            raise ValueError
        if isinstance(value, bool):
            return value
        raise ValueError
    if inner is int:
        if isinstance(value, str):
            return int(value.strip())
        if isinstance(value, bool):
            raise ValueError
        if isinstance(value, int):
            return int(value)
        if isinstance(value, float) and value.is_integer():
            return int(value)
        raise ValueError
    if inner is float:
        if isinstance(value, str):
            v = float(value.strip())
        elif isinstance(value, (int, float)) and not isinstance(value, bool):
            v = float(value)
        else:
            raise ValueError
        if not math.isfinite(v):
            raise ValueError
        return v
    if inner is str:
        if isinstance(value, str):
            return value.strip() if text else value
        raise ValueError
    if typing.get_origin(inner) is tuple:
        if isinstance(value, str):
            body = value.strip()
            if body[:1] in "[(" and body[-1:] in "])":
                body = body[1:-1]
            items = [v for v in body.split(",")] if body.strip() else []
        elif isinstance(value, (list, tuple)):
            items = list(value)
        else:
            raise ValueError
        args = typing.get_args(inner)
        if len(args) == 2 and args[1] is Ellipsis:
            kinds = [args[0]] * len(items)
        else:
            kinds = list(args)
            if len(items) != len(kinds):
                raise ValueError
        return tuple(_coerce(k, v, isinstance(v, str)) for k, v in zip(kinds, items))
    if _is_dataclass_type(inner) and isinstance(value, inner):
        return value
    if isinstance(value, str) and text:  # untyped: JSON if it reads as JSON, else the string
        try:
            return json.loads(value)
        except ValueError:
            return value
    return value


def _canonical(value):
    """A hashable JSON-like form (lists as tuples) of a typed option value."""
    if isinstance(value, list):
        return tuple(_canonical(v) for v in value)
    return value


# -- parsing and building --------------------------------------------------------------


def flatten(table: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    """A TOML table with sub-tables as dotted names: ``{"ekf": {"input_std": 1}}`` -> ``{"ekf.input_std": 1}``."""
    out: dict[str, Any] = {}
    for k, v in table.items():
        key = f"{prefix}{k}"
        if isinstance(v, Mapping):
            out.update(flatten(v, key + "."))
        else:
            out[key] = v
    return out


def parse(name: str, raw: Mapping[str, Any], *, where: str, text: bool, build: bool = True) -> dict[str, Any]:
    """Validated options of controller ``name``: unknown names, wrong types and values refused.

    Args:
        name: registered controller name.
        raw: dotted option name -> value (strings if ``text``, else typed TOML values).
        where: what the user wrote, for the error (``"--set"``, ``"--config [controller.mpc]"``).
        text: parse the values from strings.
        build: also build the controller (its range checks); False for one part of a set
            that is checked whole later.

    Returns:
        The options as a dict sorted by name, values in the annotated types (tuples for lists).

    Raises:
        ConfigError: naming ``where``, the option, the value and what is allowed.
    """
    known = controller_options(name)
    out: dict[str, Any] = {}
    for key, value in raw.items():
        key = str(key).strip()
        opt = known.get(key)
        if opt is None:
            shown = f"{key}={value}" if text else key
            raise ConfigError(f"{where}: {name} option", shown, "allowed: " + ", ".join(known) if known
                              else f"allowed: none ({name} has no options)")
        try:
            out[key] = _canonical(opt.coerce(value, text=text))
        except (TypeError, ValueError):
            raise ConfigError(f"{where}: {name} option {key}", value, f"allowed: {opt.describe()}") from None
    out = dict(sorted(out.items()))
    if build:
        check(name, out, where=where)
    return out


def check(name: str, options: Mapping[str, Any], *, where: str) -> None:
    """Build controller ``name`` with ``options`` once, so its own range checks run; re-raise naming ``where``."""
    from graspsim.controllers.core.base import make

    try:
        make(name, **options)
    except ConfigError as exc:
        field = exc.field.removeprefix(f"{name}.")
        field = field if field.startswith(f"{name} option") else f"{name} option {field}"
        raise ConfigError(f"{where}: {field}", exc.value, exc.allowed) from None


def constructor_kwargs(cls, options: Mapping[str, Any], *, name: str | None = None) -> dict[str, Any]:
    """Constructor keywords of ``cls`` from options that may hold dotted names.

    ``{"ekf.position_std": 1e-4, "applied_horizon": 0.1}`` gives ``ekf=replace(default EKFSettings,
    position_std=1e-4)``; a dataclass given whole (``ekf=EKFSettings(...)``) is the base its dotted
    fields replace. An unknown name raises :class:`ConfigError`.
    """
    who = name or getattr(cls, "name", cls.__name__)
    params = {p: (tp, default) for p, tp, default in _params(cls)}
    plain: dict[str, Any] = {}
    nested: dict[str, dict[str, Any]] = {}
    for key, value in options.items():
        head, dot, rest = key.partition(".")
        if head not in params:
            raise ConfigError(f"{who} option", key, "allowed: " + ", ".join(options_of(cls)))
        if dot:
            nested.setdefault(head, {})[rest] = value
        else:
            plain[head] = value
    for head, fields in nested.items():
        tp, default = params[head]
        inner, _ = _optional(tp)
        if not _is_dataclass_type(inner):
            raise ConfigError(f"{who} option", f"{head}.{next(iter(fields))}",
                              "allowed: " + ", ".join(options_of(cls)))
        base = plain.get(head)
        if base is None:
            base = default if isinstance(default, inner) else inner()
        plain[head] = _replace(base, fields, f"{who} option {head}")
    return plain


def _replace(obj, fields: Mapping[str, Any], where: str):
    direct: dict[str, Any] = {}
    deeper: dict[str, dict[str, Any]] = {}
    names = {f.name for f in dataclasses.fields(obj)}
    for key, value in fields.items():
        head, dot, rest = key.partition(".")
        if head not in names:
            raise ConfigError(where, key, "allowed: " + ", ".join(sorted(names)))
        if dot:
            deeper.setdefault(head, {})[rest] = value
        else:
            direct[head] = value
    for head, sub in deeper.items():
        direct[head] = _replace(direct.get(head, getattr(obj, head)), sub, f"{where}.{head}")
    return dataclasses.replace(obj, **direct)


def format_value(value: Any) -> str:
    """An option value as it is written after ``=`` (``none``, ``true``, ``0.01``, ``1e-06,1e-06``)."""
    if value is None:
        return "none"
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (tuple, list)):
        return ",".join(format_value(v) for v in value)
    return str(value)


def describe(name: str) -> list[str]:
    """One line per option of controller ``name``: key, default, allowed values."""
    return [f"{o.key} = {format_value(o.default)}  ({o.describe()})" for o in controller_options(name).values()]
