"""The ramp-hold-ramp grasp reference with smooth corners (Sec. II-B, Fig. 2) and u_r(t) (Eq. 5).

Each ramp is a linear segment with smooth blends, the textbook robot
trajectory: the velocity rises from 0 to the cruise velocity V over
``corner_width`` seconds, stays at V, and falls back to 0 over the last
``corner_width`` seconds. The blend (``corner_shape``) is

* ``"cosine"`` (default): v = V (1 - cos(pi tau / tb)) / 2, so position,
  velocity and acceleration are continuous ("smooth corners appropriate to the
  low-pass behavior of the robotic end effector", Sec. II-B);
* ``"parabolic"``: constant acceleration V / tb (LSPB), acceleration piecewise
  constant.

Either blend covers V tb / 2 of distance, so the cruise phase and the timing are
the same for both. With the paper's
defaults the jaw is at rest at 0 until t = 0, reaches the hold at t = 1 s,
holds on [1, 9] s where the tissue force is half the peak (46.21 mm for liver),
returns to 0 at t = 10 s and rests there until t_f = 20 s.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from graspsim.errors import ConfigError, require_choice, require_nonnegative, require_positive
from graspsim.params import TissueParams
from graspsim.tissues.exponential import steady_input, steady_position

CORNER_SHAPES = ("cosine", "parabolic")


@dataclass(frozen=True)
class ReferenceSpec:
    """Timing and level of the ramp-hold-ramp reference, in [s] and a fraction of the peak force."""

    hold_force_fraction: float = 0.5
    """Hold where the tissue force is this fraction of the peak force (Sec. II-B: 50 %)."""
    ramp_up_start: float = 0.0
    """Time the jaw starts to close, in [s]."""
    hold_start: float = 1.0
    """Time the hold level is reached, in [s] (Fig. 2: hold on [1, 9] s)."""
    hold_end: float = 9.0
    """Time the jaw starts to open, in [s]."""
    ramp_down_end: float = 10.0
    """Time the jaw is back at 0, in [s]."""
    corner_width: float = 0.3
    """Blend time of each smooth corner, in [s]; at most half a ramp's duration."""
    corner_shape: str = "cosine"
    """``"cosine"`` (continuous acceleration) or ``"parabolic"`` (constant-acceleration blends)."""
    t_final: float = 20.0
    """End of the run and of the cost integral, t_f in [s] (Sec. V)."""

    def __post_init__(self) -> None:
        f = self.hold_force_fraction
        if not isinstance(f, (int, float)) or not (0.0 < f < 1.0):
            raise ConfigError("reference.hold_force_fraction", f, "allowed: a number in (0, 1)")
        require_choice("reference.corner_shape", self.corner_shape, CORNER_SHAPES)
        require_nonnegative("reference.ramp_up_start", self.ramp_up_start)
        require_positive("reference.corner_width", self.corner_width)
        require_positive("reference.t_final", self.t_final)
        times = (self.ramp_up_start, self.hold_start, self.hold_end, self.ramp_down_end, self.t_final)
        names = ("ramp_up_start", "hold_start", "hold_end", "ramp_down_end", "t_final")
        for (a, na), (b, nb) in zip(zip(times, names), zip(times[1:], names[1:])):
            if not b >= a or (nb in ("hold_start", "ramp_down_end") and not b > a):
                raise ConfigError(f"reference.{nb}", b, f"allowed: a time after reference.{na} = {a}")
        shortest = min(self.hold_start - self.ramp_up_start, self.ramp_down_end - self.hold_end)
        if self.corner_width > shortest / 2:
            raise ConfigError(
                "reference.corner_width",
                self.corner_width,
                f"allowed: a width in (0, {shortest / 2:g}] s, half the shortest ramp",
            )


def _blend(tau, V, tb, cosine):
    """Distance, velocity and acceleration tau seconds into a blend from rest to V over tb."""
    if cosine:
        w = np.pi / tb
        return (0.5 * V * (tau - np.sin(w * tau) / w), 0.5 * V * (1.0 - np.cos(w * tau)),
                0.5 * V * w * np.sin(w * tau))
    A = V / tb
    return 0.5 * A * tau**2, A * tau, np.full_like(tau, A)


@dataclass(frozen=True)
class Reference:
    """The reference trajectory x_r(t) = (x1r, x2r), its acceleration and u_r(t)."""

    spec: ReferenceSpec
    tissue: TissueParams
    """The tissue the task is set on (the plant's truth): it fixes the hold position."""
    model: TissueParams | None = None
    """The tissue whose Eq. 5 gives u_r (a controller's belief); None: ``tissue``'s."""

    @property
    def hold_position(self) -> float:
        """Hold level in [m]: the position where the tissue force is the hold fraction of the peak."""
        t = self.tissue
        return float(steady_position(self.spec.hold_force_fraction * t.peak_force, t.alpha, t.beta))

    def _ramps(self):
        s, p = self.spec, self.hold_position
        return ((s.ramp_up_start, s.hold_start, p), (s.hold_end, s.ramp_down_end, -p))

    def evaluate(self, t) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(x1r [m], x2r [m/s], x1r'' [m/s^2]) at times ``t`` [s], each of the shape of ``t``."""
        t = np.asarray(t, dtype=float)
        pos = np.zeros_like(t)
        vel = np.zeros_like(t)
        acc = np.zeros_like(t)
        tb = self.spec.corner_width
        cosine = self.spec.corner_shape == "cosine"
        for t0, t1, rise in self._ramps():
            T = t1 - t0
            V = rise / (T - tb)
            tau = t - t0
            blend_in = (tau > 0) & (tau < tb)
            cruise = (tau >= tb) & (tau <= T - tb)
            blend_out = (tau > T - tb) & (tau < T)
            done = tau >= T
            rest = T - tau  # time to the end of the ramp: the out-blend mirrors the in-blend
            s_in, v_in, a_in = _blend(np.where(blend_in, tau, 0.0), V, tb, cosine)
            s_out, v_out, a_out = _blend(np.where(blend_out, rest, 0.0), V, tb, cosine)
            pos += np.select(
                [blend_in, cruise, blend_out, done], [s_in, V * (tau - 0.5 * tb), rise - s_out, rise], 0.0
            )
            vel += np.select([blend_in, cruise, blend_out], [v_in, V, v_out], 0.0)
            acc += np.select([blend_in, blend_out], [a_in, -a_out], 0.0)
        return pos, vel, acc

    def position(self, t) -> np.ndarray:
        """x1r(t) in [m]."""
        return self.evaluate(t)[0]

    def velocity(self, t) -> np.ndarray:
        """x2r(t) = d x1r/dt in [m/s] (exact derivative)."""
        return self.evaluate(t)[1]

    def steady_input(self, t) -> np.ndarray:
        """u_r(t) = alpha (exp(beta x1r(t)) - 1) in [N], Eq. 5, with the alpha and beta of ``model``
        (else of ``tissue``): the force that holds x1r(t) on the tissue one believes in."""
        t_u = self.model if self.model is not None else self.tissue
        return steady_input(self.position(t), t_u.alpha, t_u.beta)


class ReferenceSamples(NamedTuple):
    """The reference at every sample time t_k = k dt, k = 0..N; read-only arrays."""

    x1r: np.ndarray
    """(N+1,) position in [m]."""
    x2r: np.ndarray
    """(N+1,) velocity in [m/s]."""
    acceleration: np.ndarray
    """(N+1,) acceleration in [m/s^2]."""
    x_ref: np.ndarray
    """(N+1, 2) (x1r, x2r) stacked."""
    u_ref: np.ndarray
    """(N+1,) u_r of Eq. 5 in [N]."""


@functools.lru_cache(maxsize=4)  # ~8 MiB each at 200,000 samples: a sweep over truths meets one per cell
def sampled_reference(spec: ReferenceSpec, tissue: TissueParams, n: int, sample_period: float) -> ReferenceSamples:
    """The reference at t_k = k sample_period, k = 0..n, cached and read-only.

    Every run of a sweep shares one scenario's reference; computing it once per
    process keeps it out of the per-run cost.
    """
    t = np.arange(n + 1) * sample_period
    x1r, x2r, acc = Reference(spec, tissue).evaluate(t)
    x_ref = np.stack([x1r, x2r], axis=1)
    u_ref = steady_input(x1r, tissue.alpha, tissue.beta)
    arrays = ReferenceSamples(x1r, x2r, acc, x_ref, u_ref)
    for a in arrays:
        a.flags.writeable = False
    return arrays
