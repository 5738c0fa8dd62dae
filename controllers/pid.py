"""PID on the position error, Sec. IV-A: u = Kp e + Ki int e dt + Kd e', e = x1r - y1.

The paper's gains (Sec. V) are Kp = 720, Ki = 3100, Kd = 8, found there by particle
swarm tuning (:mod:`controllers.pso`). The law itself is :func:`controllers.laws.pid_law`;
the plain path (:meth:`PID.act`) and the compiled loop evaluate it on the same
``params``/``state`` arrays, so both paths give the same numbers.

Layout handed to the law (see :func:`controllers.laws.pid_law`):

======  =====================================================================
params  (Kp [N/m], Ki [N/(m s)], Kd [N s/m], dt [s], derivative mode (0 velocity,
        1 difference), filter coefficient exp(-dt/tau) (0 = off), anti-windup
        (1/0), u_max [N] = peak force)
state   (integral of e [m s], previous y1 [m], filtered e' [m/s], started (0/1))
row     (x1r(t_k) [m], x2r(t_k) [m/s])
======  =====================================================================

The integral is the forward-rectangle sum of e over the periods before t_k (the
force of sample k uses the integral up to t_k, then e_k dt is added).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

from controllers import laws
from controllers.base import CompiledLaw, Controller, register
from graspsim.errors import ConfigError, require_choice, require_nonnegative

DERIVATIVES = ("velocity", "difference")


@dataclass(frozen=True)
class PIDGains:
    """PID gains; defaults are the paper's tuned values (Sec. V)."""

    kp: float = 720.0
    """Kp: proportional gain in [N/m]."""
    ki: float = 3100.0
    """Ki: integral gain in [N/(m s)]."""
    kd: float = 8.0
    """Kd: derivative gain in [N s/m]."""

    def __post_init__(self) -> None:
        for name in ("kp", "ki", "kd"):
            require_nonnegative(f"pid.{name}", getattr(self, name))

    def as_array(self) -> np.ndarray:
        """(Kp, Ki, Kd) as float64 (3,)."""
        return np.array([self.kp, self.ki, self.kd], dtype=float)


@dataclass(frozen=True)
class PIDOptions:
    """How the derivative is taken, filtered, and how the integrator is protected.

    The derivative filter is off by default (``derivative_filter = 0``). Under the
    paper preset the sensor measures the velocity (``measurement =
    "position_velocity"``) and the derivative is e' = x2r - y2 with no
    differentiation at all: 5 % velocity noise (3.66 mm/s) reaches the force as
    only Kd x 3.66 mm/s = 0.03 N, far below the Kp x 3.66 mm = 2.6 N of the
    position noise, so a filter would only add phase lag. With ``derivative =
    "difference"`` (required when only the position is measured) the backward
    difference turns position noise sigma into a velocity noise sqrt(2) sigma / dt
    (52 m/s at 5 %, 0.1 ms: Kd x 52 = 414 N, far past the 50 N limit); there a
    filter of tau ~ 1-10 ms is needed and should be set explicitly. The velocity
    "instability" the paper reports for PID under output noise thus depends on
    this choice, which is recorded in :meth:`PID.info`.
    """

    derivative: str = "velocity"
    """``"velocity"``: e' = x2r - y2 from the measured velocity; ``"difference"``:
    e' = x2r - (y1_k - y1_{k-1}) / dt, the backward difference of the measured position."""
    derivative_filter: float = 0.0
    """Time constant tau in [s] of a first-order low-pass on e' (exact discretisation,
    coefficient exp(-dt/tau)); 0 turns it off."""
    anti_windup: bool = True
    """Conditional integration: hold the integral while |u| >= peak force and e pushes
    further into saturation. (The +-peak force limit itself is always on, in the plant.)"""

    def __post_init__(self) -> None:
        require_choice("pid.derivative", self.derivative, DERIVATIVES)
        require_nonnegative("pid.derivative_filter", self.derivative_filter)
        if not isinstance(self.anti_windup, bool):
            raise ConfigError("pid.anti_windup", self.anti_windup, "allowed: True or False")


@register("pid")
class PID(Controller):
    """PID on the position error with the paper's gains by default (Sec. IV-A, V).

    Construct with ``gains=PIDGains(...)``/``options=PIDOptions(...)`` or with the
    flat keywords ``kp, ki, kd, derivative, derivative_filter, anti_windup`` (which
    is what :func:`controllers.base.make` passes).
    """

    has_compiled = True

    def __init__(
        self,
        *,
        gains: PIDGains | None = None,
        options: PIDOptions | None = None,
        kp: float | None = None,
        ki: float | None = None,
        kd: float | None = None,
        derivative: str | None = None,
        derivative_filter: float | None = None,
        anti_windup: bool | None = None,
    ) -> None:
        g = gains or PIDGains()
        flat_g = {k: v for k, v in (("kp", kp), ("ki", ki), ("kd", kd)) if v is not None}
        self.gains = PIDGains(**{**asdict(g), **{k: float(v) for k, v in flat_g.items()}})
        o = options or PIDOptions()
        flat_o = {
            k: v
            for k, v in (
                ("derivative", derivative),
                ("derivative_filter", derivative_filter),
                ("anti_windup", anti_windup),
            )
            if v is not None
        }
        self.options = PIDOptions(**{**asdict(o), **flat_o})
        self._params = np.zeros(8)
        self._state = np.zeros(4)
        self._table = np.zeros((0, 2))

    def reset(self, scenario) -> None:
        conv = scenario.conventions
        opt = self.options
        if conv.measurement == "position" and opt.derivative == "velocity":
            raise ConfigError(
                "pid.derivative",
                opt.derivative,
                'allowed: "difference" when measurement = "position" (no velocity is measured)',
            )
        dt = conv.sample_period
        n = scenario.n_samples
        x1r, x2r, _ = scenario.reference_samples()
        self._table = np.ascontiguousarray(np.stack([x1r[:n], x2r[:n]], axis=1))
        tau = opt.derivative_filter
        fa = math.exp(-dt / tau) if tau > 0.0 else 0.0
        self._params = np.array(
            [
                self.gains.kp,
                self.gains.ki,
                self.gains.kd,
                dt,
                0.0 if opt.derivative == "velocity" else 1.0,
                fa,
                1.0 if opt.anti_windup else 0.0,
                scenario.tissue.peak_force,
            ],
            dtype=float,
        )
        self._state = np.zeros(4)

    def act(self, k, t, y) -> float:
        return laws.pid_law(self._params, self._state, self._table[k], float(y[0]), float(y[1]))

    def compiled(self, k, t, y) -> CompiledLaw:
        return CompiledLaw(laws.PID, self._params, self._state, self._table, self._table.shape[0])

    def info(self) -> dict:
        return {"name": self.name, **asdict(self.gains), **asdict(self.options)}
