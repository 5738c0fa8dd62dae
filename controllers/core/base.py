"""The controller interface, the compiled-law record and the registry by name.

A controller is driven by :func:`graspsim.runner.run` in one of two ways, which
must give the same numbers (``tests/test_runner.py``):

* the plain path calls :meth:`Controller.act` at every sample;
* the fast path asks :meth:`Controller.compiled` for a :class:`CompiledLaw`, a
  law the compiled loop of :mod:`graspsim.fastloop` evaluates at every sample
  without Python, valid up to a sample index. A re-planning controller (MPC)
  returns one law per plan; a feedback law returns one law for the whole run.

Both paths evaluate the same scalar law functions of :mod:`graspsim.controllers.core.laws`.
"""

from __future__ import annotations

import abc
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Callable

import numpy as np

from graspsim.controllers.core.lawparams import LawParams
from graspsim.errors import ConfigError

if TYPE_CHECKING:
    from graspsim.presets import Scenario


@dataclass
class CompiledLaw:
    """A law for the compiled loop: ``u_k = law(kind, params, state, table[k], y1_k, y2_k)``.

    ``state`` is updated in place by both paths (integrators, filters).

    Raises:
        TypeError: ``params`` is not the record type of ``kind`` (:data:`laws.LAWS`). An unknown
            ``kind`` is refused by the runner, which names the controller.
    """

    kind: int
    """Which law of :mod:`graspsim.controllers.core.laws` (``TABLE``, ``PID``, ``FLDB``...)."""
    params: LawParams
    """Fixed parameters by name (gains, model constants): the kind's record of
    :mod:`graspsim.controllers.core.lawparams`."""
    state: np.ndarray
    """Mutable controller state, float64."""
    table: np.ndarray
    """Time-indexed inputs of shape (N, ncol): reference samples or a planned force."""
    valid_until: int
    """First sample index at which this law no longer applies (re-plan there)."""
    packed: np.ndarray = field(init=False, repr=False)
    """``params`` laid out for the compiled loop (:meth:`LawParams.pack`)."""

    def __post_init__(self) -> None:
        from graspsim.controllers.core.laws import LAWS

        if not isinstance(self.params, LawParams):
            raise TypeError(f"CompiledLaw params {type(self.params).__name__}: allowed: a record of "
                            "graspsim.controllers.core.lawparams, not a bare array")
        if self.kind in LAWS and type(self.params) is not LAWS[self.kind][2]:
            name, _, want = LAWS[self.kind]
            raise TypeError(f"CompiledLaw params {type(self.params).__name__} for law {name}: "
                            f"allowed: {want.__name__}")
        self.packed = self.params.pack()


class Controller(abc.ABC):
    """reset -> (act at every sample | compiled per segment) -> info."""

    name: str = "controller"
    has_compiled: bool = False
    """True if :meth:`compiled` gives a law for the compiled loop."""
    requires_options: bool = False
    """True if the controller cannot run on its defaults (``policy`` needs a policy): commands
    that run every controller by default leave it out."""

    @abc.abstractmethod
    def reset(self, scenario: "Scenario") -> None:
        """Prepare for a run of ``scenario`` (precompute tables, zero the state)."""

    @abc.abstractmethod
    def act(self, k: int, t: float, y: np.ndarray) -> float:
        """Force command in [N] at sample ``k``, time ``t`` [s], from measurement ``y`` (2,).

        ``y = (position [m], velocity [m/s])``; the velocity is NaN when the sensor
        measures the position only.
        """

    def compiled(self, k: int, t: float, y: np.ndarray) -> CompiledLaw | None:
        """The law from sample ``k`` on for the compiled loop, or None if there is none."""
        return None

    def known_model_twin(self) -> "Controller | None":
        """The known-model twin of a learner, or None if this controller learns nothing.

        The twin is the same controller with the same information: the same estimator (what the
        scenario measures, the same assumed noise levels) and the same re-plan interval, its
        model fixed and its learning off. ``NAME@model=truth`` runs the twin on the truth, so a
        learner is compared with what it would do if it knew the tissue (never with a baseline
        that measures less or re-plans less often).
        """
        return None

    def check(self, scenario: "Scenario") -> None:
        """Refuse (:class:`ConfigError`) options that do not fit ``scenario``, cheaply, before any run.

        :meth:`reset` calls it too; a sweep calls it once per controller before it starts.
        """

    def info(self) -> dict[str, Any]:
        """Settings and solver statistics of the last run, JSON-serialisable."""
        return {"name": self.name}

    def trace(self) -> dict[str, np.ndarray]:
        """Arrays of the last run for inspection (MPC: its plans), not JSON: none by default."""
        return {}


_REGISTRY: dict[str, Callable[..., Controller]] = {}


def register(name: str):
    """Class decorator: make a controller constructible by name (the built-ins use it; an installed
    package registers names through the entry-point group of :mod:`.plugins` instead)."""

    def deco(cls):
        cls.name = name
        _REGISTRY[name] = cls
        return cls

    return deco


def builtins() -> tuple[str, ...]:
    """Names of the controllers of this package."""
    _load_all()
    return tuple(sorted(_REGISTRY))


def is_builtin(name: str) -> bool:
    return name in builtins()


def available() -> tuple[str, ...]:
    """Names of every registered controller: the built-ins, then the installed entry points
    (:data:`.plugins.ENTRY_POINT_GROUP`) whose names no built-in takes."""
    from graspsim.controllers.core import plugins

    own = builtins()
    return own + tuple(sorted(n for n in plugins.entry_points() if n not in own))


def runnable_by_default() -> tuple[str, ...]:
    """:func:`available` without the controllers that need options to run (``policy``)."""
    return tuple(n for n in available() if not getattr(controller_class(n), "requires_options", False))


def allowed_names() -> str:
    """What a controller name may be, for messages."""
    from graspsim.controllers.core.plugins import IMPORT_PATH

    return "allowed: one of " + ", ".join(available()) + f", or an import path {IMPORT_PATH}"


def controller_class(name: str, field: str = "controller") -> Callable[..., Controller]:
    """The class of controller ``name``: a built-in, an entry point or an import path
    ``package.module:ClassName`` (:mod:`.plugins`); ConfigError naming ``field`` otherwise."""
    from graspsim.controllers.core import plugins

    _load_all()
    if name in _REGISTRY:
        return _REGISTRY[name]
    if not isinstance(name, str) or not name:
        raise ConfigError(field, name, allowed_names())
    try:
        return plugins.load(name, field)
    except KeyError:
        raise ConfigError(field, name, allowed_names()) from None


def origin(name: str) -> str:
    """Where controller ``name`` comes from: ``built-in``, an entry point, or an import path."""
    from graspsim.controllers.core import plugins

    return "built-in" if is_builtin(name) else plugins.origin(name)


def make(name: str, **options: Any) -> Controller:
    """A controller by name, with keyword options passed to its constructor.

    Options may use the dotted names of :mod:`graspsim.controllers.core.options` for the fields
    of a dataclass parameter: ``make("mpc", **{"ekf.position_std": 1e-4})``. An unknown
    option raises :class:`ConfigError`. An external controller (:mod:`.plugins`) comes inside
    its guard, :class:`~graspsim.controllers.core.plugins.GuardedController`.
    """
    from graspsim.controllers.core.options import constructor_kwargs

    cls = controller_class(name)
    if name in _REGISTRY:
        return cls(**constructor_kwargs(cls, options))
    from graspsim.controllers.core.plugins import GuardedController

    kwargs = constructor_kwargs(cls, options, name=name)
    try:
        inner = cls(**kwargs)
    except ConfigError:
        raise
    except (TypeError, ValueError) as exc:  # the external class's own refusal of a value
        raise ConfigError(f"{name} options", dict(options), f"allowed: options its constructor takes ({exc})") from None
    return GuardedController(inner, name)


def _load_all() -> None:
    """Import every module of :mod:`graspsim.controllers`, so that each registers its names."""
    global _LOADED
    if _LOADED:
        return
    import importlib
    import pkgutil

    import graspsim.controllers as package

    for mod in pkgutil.walk_packages(package.__path__, package.__name__ + "."):
        importlib.import_module(mod.name)
    _LOADED = True


_LOADED = False
