"""PID on the position error, Sec. IV-A: u = Kp e + Ki int e dt + Kd e', e = x1r - y1.

The paper's gains (Sec. V) are Kp = 720, Ki = 3100, Kd = 8, found there by particle
swarm tuning (:mod:`graspsim.tuning.pso`). The law itself is :func:`graspsim.controllers.core.laws.pid_law`;
the plain path (:meth:`PID.act`) and the compiled loop evaluate it on the same
``params``/``state`` arrays, so both paths give the same numbers.

Layout handed to the law (see :func:`graspsim.controllers.core.laws.pid_law`):

======  =====================================================================
params  (Kp [N/m], Ki [N/(m s)], Kd [N s/m], dt [s], derivative mode (0 velocity,
        1 difference), filter coefficient exp(-dt/tau) (0 = off), anti-windup
        (1/0), u_max [N] = peak force, 1/dt [1/s])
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

from graspsim.controllers.core import laws
from graspsim.controllers.core.base import CompiledLaw, Controller, register
from graspsim.controllers.core.lawparams import PIDParams
from graspsim.errors import ConfigError, require_choice, require_nonnegative, require_positive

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

    Default: the textbook PID of a controller that "requires only minimal knowledge
    of the system" (Sec. IV-A): the derivative of the measured *position* error by
    backward difference, through a first-order filter of time constant
    tau = Td / N with Td = Kd / Kp and N = 10 (Astrom & Hagglund's usual N in
    2..20; 1.1 ms for the paper's gains). This is what the paper's numbers imply:
    with it our PID costs 1.07x, 1.02x, 1.12x and 1.06x the paper's J without
    noise, with 5 % input, 5 % output and both noises, and it shows the paper's
    velocity "instability" under output noise -- the differentiated position
    noise, sqrt(2) sigma / dt before the filter. With ``derivative =
    "velocity"`` (e' = x2r - y2 from a measured velocity) 5 % velocity noise
    reaches the force as only Kd x 3.66 mm/s = 0.03 N; the output-noise cost then
    falls to ~1/12 of the paper's. The choice is recorded in :meth:`PID.info`.
    """

    derivative: str = "difference"
    """``"velocity"``: e' = x2r - y2 from the measured velocity; ``"difference"``:
    e' = x2r - (y1_k - y1_{k-1}) / dt, the backward difference of the measured position."""
    derivative_filter: float | None = None
    """Time constant tau in [s] of a first-order low-pass on e' (exact discretisation,
    coefficient exp(-dt/tau)); 0 turns it off; None is Td / N = Kd / (N Kp)."""
    filter_ratio: float = 10.0
    """N of tau = Td / N when ``derivative_filter`` is None."""
    anti_windup: bool = True
    """Conditional integration: hold the integral while |u| >= peak force and e pushes
    further into saturation. (The +-peak force limit itself is always on, in the plant.)"""

    def __post_init__(self) -> None:
        require_choice("pid.derivative", self.derivative, DERIVATIVES)
        if self.derivative_filter is not None:
            require_nonnegative("pid.derivative_filter", self.derivative_filter)
        require_positive("pid.filter_ratio", self.filter_ratio)
        if not isinstance(self.anti_windup, bool):
            raise ConfigError("pid.anti_windup", self.anti_windup, "allowed: True or False")


@register("pid")
class PID(Controller):
    """PID on the position error with the paper's gains by default (Sec. IV-A, V).

    Construct with ``gains=PIDGains(...)``/``options=PIDOptions(...)`` or with the
    flat keywords ``kp, ki, kd, derivative, derivative_filter, filter_ratio, anti_windup``
    (which is what :func:`graspsim.controllers.core.base.make` passes, and what ``--set`` names).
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
        filter_ratio: float | None = None,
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
                ("filter_ratio", filter_ratio),
                ("anti_windup", anti_windup),
            )
            if v is not None
        }
        self.options = PIDOptions(**{**asdict(o), **flat_o})
        self._record = PIDParams(*np.zeros(9))
        self._params = self._record.pack()
        self._state = np.zeros(4)
        self._table = np.zeros((0, 2))

    @property
    def filter_time_constant(self) -> float:
        """tau of the derivative filter in [s]: the option, or Td / N = Kd / (N Kp)."""
        o, g = self.options, self.gains
        if o.derivative_filter is not None:
            return o.derivative_filter
        return g.kd / (o.filter_ratio * g.kp) if g.kp > 0 else 0.0

    def check(self, scenario) -> None:
        if scenario.conventions.measurement == "position" and self.options.derivative == "velocity":
            raise ConfigError(
                "pid.derivative",
                self.options.derivative,
                'allowed: "difference" when measurement = "position" (no velocity is measured)',
            )

    def reset(self, scenario) -> None:
        self.check(scenario)
        conv = scenario.conventions
        opt = self.options
        dt = conv.sample_period
        n = scenario.n_samples
        ref = scenario.reference_samples()
        self._table = np.ascontiguousarray(ref.x_ref[:n])
        tau = self.filter_time_constant
        fa = math.exp(-dt / tau) if tau > 0.0 else 0.0
        self._record = PIDParams(
            kp=self.gains.kp,
            ki=self.gains.ki,
            kd=self.gains.kd,
            dt=dt,
            derivative_mode=0.0 if opt.derivative == "velocity" else 1.0,
            filter_alpha=fa,
            anti_windup=1.0 if opt.anti_windup else 0.0,
            u_max=scenario.actuator_limit,
            inv_dt=1.0 / dt,
        )
        self._params = self._record.pack()
        self._state = np.zeros(4)

    def act(self, k, t, y) -> float:
        return laws.pid_law(self._params, self._state, self._table[k], float(y[0]), float(y[1]))

    def compiled(self, k, t, y) -> CompiledLaw:
        return CompiledLaw(laws.PID, self._record, self._state, self._table, self._table.shape[0])

    def info(self) -> dict:
        return {"name": self.name, **asdict(self.gains), **asdict(self.options),
                "filter_time_constant": self.filter_time_constant}
