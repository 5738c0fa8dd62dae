"""A probing signal that makes beta observable during the hold (``probe.*`` of ``fldb-adaptive``)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from graspsim.errors import require_choice, require_nonnegative, require_positive

PROBE_SIGNALS = ("none", "reference", "input")


@dataclass(frozen=True)
class ProbeSettings:
    """An optional probing signal that makes beta observable during the hold.

    A sine of ``amplitude`` at ``frequency`` on the reference position (``"reference"``, [m]) or
    on the commanded force (``"input"``, [N]), over [start, end] (default: the hold), faded in
    and out over ``taper`` seconds (a sin^2 window) so that it starts and ends smoothly. Its
    cost in J is measured, never assumed (:mod:`graspsim.experiments.identify`).
    """

    signal: str = "none"
    """Where the probe goes: ``"none"``, ``"reference"`` (amplitude in m) or ``"input"`` (in N)."""
    amplitude: float = 0.0
    """Amplitude in [m] (reference) or [N] (input)."""
    frequency: float = 1.0
    """Frequency in [Hz]."""
    start: float | None = None
    """Start time in [s]; None: the reference's hold start."""
    end: float | None = None
    """End time in [s]; None: the reference's hold end."""
    taper: float = 0.25
    """Fade-in and fade-out time in [s]."""

    def __post_init__(self) -> None:
        require_choice("probe.signal", self.signal, PROBE_SIGNALS)
        require_nonnegative("probe.amplitude", self.amplitude)
        require_positive("probe.frequency", self.frequency)
        for name in ("start", "end"):
            if getattr(self, name) is not None:
                require_nonnegative(f"probe.{name}", getattr(self, name))
        require_nonnegative("probe.taper", self.taper)

    def samples(self, t: np.ndarray, reference_spec) -> np.ndarray:
        """The probe at the times ``t`` [s] (N,), in its own unit; zero outside [start, end]."""
        t = np.asarray(t, float)
        if self.signal == "none" or self.amplitude == 0.0:
            return np.zeros_like(t)
        t0 = reference_spec.hold_start if self.start is None else self.start
        t1 = reference_spec.hold_end if self.end is None else self.end
        if t1 <= t0:
            return np.zeros_like(t)
        tau = np.clip(t - t0, 0.0, None)
        w = np.ones_like(t)
        if self.taper > 0:
            up = np.clip((t - t0) / self.taper, 0.0, 1.0)
            down = np.clip((t1 - t) / self.taper, 0.0, 1.0)
            w = np.sin(0.5 * np.pi * np.minimum(up, down)) ** 2
        w[(t < t0) | (t > t1)] = 0.0
        return self.amplitude * w * np.sin(2.0 * np.pi * self.frequency * tau)
