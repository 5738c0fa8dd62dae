"""Controllers from outside the package: an import path, an entry point, and the guard around them.

A controller is any class with

* ``reset(self, scenario)``: prepare a run of :class:`graspsim.presets.Scenario` (the
  controllers' view: the belief, the reference, the sample period);
* ``act(self, t, y)``: the force command in [N] at time ``t`` [s] from the measurement ``y``,
  an array ``(position [m], velocity [m/s] or NaN)`` as the scenario measures it;
* optionally ``info(self) -> dict``, recorded with the result;
* optionally ``compiled(self, t, y)``, a :class:`~graspsim.controllers.core.base.CompiledLaw`
  of a built-in law kind for the compiled loop (the fast path), with ``has_compiled = True``.

Its keyword arguments are its options, typed by their annotations
(:mod:`graspsim.controllers.core.options`), exactly as for the built-ins. A subclass of
:class:`~graspsim.controllers.core.base.Controller` may be given too; it keeps the full
interface (``act(k, t, y)``, ``compiled(k, t, y)``).

Such a class is named in two ways, wherever a built-in name is accepted:

* an **import path** ``package.module:ClassName`` (found on ``sys.path``, and in the current
  folder);
* an **entry point** of the group :data:`ENTRY_POINT_GROUP` in an installed package's metadata
  (``[project.entry-points."graspsim.controllers"] mine = "mypkg.ctrl:Mine"``), by its name.

Every external controller runs inside :class:`GuardedController`, which turns misbehaviour
into :class:`~graspsim.errors.ControllerFailure` (a recorded failure of that run): an exception
from its code, a command that is not one finite number, or a run over its time limit.
"""

from __future__ import annotations

import functools
import hashlib
import importlib
import inspect
import math
import time
from typing import Any

import numpy as np

from graspsim.controllers.core.base import Controller
from graspsim.errors import ConfigError, ControllerFailure, GraspsimError

ENTRY_POINT_GROUP = "graspsim.controllers"
"""The entry-point group through which an installed package registers controller names."""

IMPORT_PATH = "package.module:ClassName"
"""The form of an import path, for messages."""

PROTOCOL = "a class with reset(scenario) and act(t, y)"
"""What an external controller must be, for messages."""

STATUS_TIME_LIMIT = "time_limit"
"""The failure status of a run that exceeded its time limit."""


def is_import_path(name: str) -> bool:
    """True for ``package.module:ClassName``."""
    return ":" in name


@functools.lru_cache(maxsize=1)
def entry_points() -> dict[str, Any]:
    """The installed entry points of :data:`ENTRY_POINT_GROUP`, by name (first one of a name wins)."""
    from importlib.metadata import entry_points as _eps

    out: dict[str, Any] = {}
    for ep in _eps(group=ENTRY_POINT_GROUP):
        out.setdefault(ep.name, ep)
    return out


def _check_class(name: str, obj: Any, field: str) -> type:
    if not isinstance(obj, type):
        raise ConfigError(field, name, f"allowed: {PROTOCOL}; {name} is a {type(obj).__name__}")
    missing = [m for m in ("reset", "act") if not callable(getattr(obj, m, None))]
    if missing:
        raise ConfigError(field, name, f"allowed: {PROTOCOL}; {obj.__name__} has no " + " and no ".join(missing))
    return obj


def _search_current_folder() -> None:
    """Let an import path name a module of the current folder (``graspsim run --controller
    mine:C`` beside ``mine.py``), as ``python -m`` does: the folder goes last on ``sys.path``, so it
    never shadows an installed package. Worker processes inherit the path."""
    import os
    import sys

    here = os.getcwd()
    if here not in sys.path and "" not in sys.path:
        sys.path.append(here)


def import_object(path: str, field: str, what: str = IMPORT_PATH) -> Any:
    """The object an import path ``package.module:name`` stands for (the current folder searched
    too); ConfigError naming ``field`` if it does not import."""
    module_name, _, attr = str(path).partition(":")
    if not module_name or not attr:
        raise ConfigError(field, path, f"allowed: an import path {what}")
    _search_current_folder()
    try:
        obj: Any = importlib.import_module(module_name)
    except Exception as exc:  # ImportError, or an error while the module runs
        raise ConfigError(field, path, f"allowed: an importable {what} "
                                       f"(import {module_name}: {type(exc).__name__}: {exc})") from None
    for part in attr.split("."):
        if not hasattr(obj, part):
            raise ConfigError(field, path, f"allowed: an importable {what} (module {module_name} has no {attr})")
        obj = getattr(obj, part)
    return obj


def load(name: str, field: str = "--controller") -> type:
    """The class an import path or an entry-point name stands for; ConfigError if it does not import
    or is not a controller."""
    if is_import_path(name):
        return _check_class(name, import_object(name, field), field)
    ep = entry_points().get(name)
    if ep is None:
        raise KeyError(name)
    try:
        obj = ep.load()
    except Exception as exc:
        raise ConfigError(field, name, f"allowed: an entry point of {ENTRY_POINT_GROUP} that loads "
                                       f"({ep.value}: {type(exc).__name__}: {exc})") from None
    return _check_class(name, obj, field)


def origin(name: str) -> str:
    """Where an external name comes from, in words."""
    if is_import_path(name):
        return "import path"
    ep = entry_points().get(name)
    if ep is None:
        return "unknown"
    dist = getattr(ep, "dist", None)
    who = f"{dist.name} {dist.version}" if dist is not None else "an installed package"
    return f"entry point {ep.value} ({who})"


def source_digest(cls: type) -> str:
    """SHA-256 (16 hex digits) of the source file of ``cls``'s module, so that a result store never
    reuses the results of an edited external controller; "" if the file cannot be read."""
    try:
        path = inspect.getsourcefile(cls)
        with open(path, "rb") as fh:  # type: ignore[arg-type]
            return hashlib.sha256(fh.read()).hexdigest()[:16]
    except (OSError, TypeError):
        return ""


class GuardedController(Controller):
    """An external controller behind the :class:`~graspsim.controllers.core.base.Controller`
    interface, failing its run (:class:`ControllerFailure`) instead of the sweep.

    Args:
        inner: the external controller instance.
        name: the name it was made by (import path or entry point).
        time_limit: seconds a run may take from :meth:`reset`; None: no limit. Checked at
            every call into the controller (a call that never returns is stopped by the sweep's
            alarm, :func:`graspsim.experiments.runs.run_one`).
    """

    def __init__(self, inner: Any, name: str) -> None:
        self.inner = inner
        self.name = name
        self._full = isinstance(inner, Controller)  # act(k, t, y) and compiled(k, t, y)
        self.has_compiled = bool(getattr(inner, "has_compiled", False)) and callable(getattr(inner, "compiled", None))
        self.time_limit: float | None = None
        self._deadline = math.inf

    def _fail(self, reason: str, status: str = "controller_error") -> ControllerFailure:
        return ControllerFailure(self.name, reason, status=status)

    def _call(self, what: str, fn, *args):
        if time.perf_counter() > self._deadline:
            raise self._fail(f"exceeded the time limit of {self.time_limit:g} s per run", STATUS_TIME_LIMIT)
        try:
            return fn(*args)
        except GraspsimError:  # its own failures and graspsim's errors keep their kind
            raise
        except Exception as exc:
            raise self._fail(f"{what} raised {type(exc).__name__}: {exc}") from exc

    def check(self, scenario) -> None:
        check = getattr(self.inner, "check", None)
        if callable(check):
            check(scenario)

    def reset(self, scenario) -> None:
        self._deadline = math.inf if self.time_limit is None else time.perf_counter() + self.time_limit
        self._call("reset", self.inner.reset, scenario)

    def act(self, k: int, t: float, y: np.ndarray) -> float:
        u = self._call("act", self.inner.act, k, t, y) if self._full else self._call("act", self.inner.act, t, y)
        return self._force(u, t)

    def _force(self, u: Any, t: float) -> float:
        try:
            a = np.asarray(u, dtype=float)
        except (TypeError, ValueError):
            raise self._fail(f"act returned {type(u).__name__} at t = {t:.6g} s; allowed: one number, the force "
                             "in N") from None
        if a.shape not in ((), (1,)):
            raise self._fail(f"act returned an array of shape {a.shape} at t = {t:.6g} s; allowed: one number, "
                             "the force in N")
        v = float(a.reshape(()))
        if not math.isfinite(v):
            raise self._fail(f"act returned {v} at t = {t:.6g} s; allowed: a finite force in N")
        return v

    def compiled(self, k: int, t: float, y: np.ndarray):
        fn = self.inner.compiled
        law = self._call("compiled", fn, k, t, y) if self._full else self._call("compiled", fn, t, y)
        return law

    def known_model_twin(self) -> "GuardedController | None":
        """The external controller's own twin (its ``known_model_twin()``, if it has one), guarded
        the same way; None if it learns nothing."""
        fn = getattr(self.inner, "known_model_twin", None)
        twin = self._call("known_model_twin", fn) if callable(fn) else None
        if twin is None:
            return None
        guarded = GuardedController(twin, self.name)
        guarded.time_limit = self.time_limit
        return guarded

    def info(self) -> dict[str, Any]:
        import json

        out: dict[str, Any] = {"name": self.name}
        fn = getattr(self.inner, "info", None)
        if callable(fn):
            got = self._call("info", fn)
            if not isinstance(got, dict):
                raise self._fail(f"info returned {type(got).__name__}; allowed: a dict")
            out.update(json.loads(json.dumps(got, default=str)))  # JSON-serialisable, whatever it held
            out["name"] = self.name
        return out

    def trace(self) -> dict[str, np.ndarray]:
        fn = getattr(self.inner, "trace", None)
        return dict(fn()) if callable(fn) else {}
