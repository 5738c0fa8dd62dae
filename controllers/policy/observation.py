"""The observation of a grasp policy: one layout, one function, for the environment and the runner.

At a control instant t_k (every ``control_period``, a whole number M of sample periods) the
policy sees the vector

====================  =====================================================  ===============
entries               what                                                   scale (normalize)
====================  =====================================================  ===============
0, 1                  the measurement y_k = (position, velocity) as the      max_position,
                      scenario measures it (velocity 0 when only the         max_velocity
                      position is measured)
2, 3, 4               the reference now: x1r(t_k), x2r(t_k) and u_r(t_k),    max_position,
                      Eq. 5 on the belief                                    max_velocity, peak
5 .. 4 + P            the preview: x1r(t_k + i M dt), i = 1..P (held at its  max_position
                      final value past the grasp)
5 + P                 the time as a fraction of the grasp, t_k / t_final     1
6 + P                 the last command, clipped to +-peak (the force held    peak
                      over the previous control period; 0 at the start)
====================  =====================================================  ===============

so ``size = P + 7``. The scales are the belief's (:class:`~graspsim.params.TissueParams`
``max_position``, ``max_velocity``, ``peak_force``), or 1 with ``normalize=False``: in SI units.

Everything but the measurement and the last command is known before the run: it is one row of
:func:`reference_rows` per sample, already scaled. :func:`fill_observation` assembles the vector;
it is plain Python marked ``register_jitable``, so the Gymnasium environment
(:mod:`graspsim.envs`) and the compiled law of a linear policy
(:func:`graspsim.controllers.policy.linear.linear_policy_law`) build it with the same code.
"""

from __future__ import annotations

import hashlib
import json
import math
from dataclasses import asdict, dataclass

import numpy as np
from numba.extending import register_jitable

from graspsim.errors import ConfigError
from graspsim.tissues.exponential import steady_input

MEASUREMENTS = ("position_velocity", "position")


@dataclass(frozen=True)
class ObservationLayout:
    """What a policy observes and how often it acts."""

    preview: int = 10
    """P, future reference positions in the observation, one per control period."""
    control_period: float = 1e-3
    """Seconds between the policy's actions [s], a whole multiple of the sample period; the force is
    held in between."""
    normalize: bool = True
    """Scale every entry to O(1) by the belief's position, velocity and force scales."""
    measurement: str = "position_velocity"
    """The scenario's measurement convention the policy was made for."""

    def __post_init__(self) -> None:
        if isinstance(self.preview, bool) or not isinstance(self.preview, (int, np.integer)) or self.preview < 0:
            raise ConfigError("preview", self.preview, "allowed: a whole number >= 0 of reference samples")
        object.__setattr__(self, "preview", int(self.preview))
        cp = self.control_period
        if isinstance(cp, bool) or not isinstance(cp, (int, float)) or not math.isfinite(cp) or cp <= 0:
            raise ConfigError("control_period", cp, "allowed: a period > 0 in s, a whole multiple of the sample period")
        object.__setattr__(self, "control_period", float(cp))
        if not isinstance(self.normalize, bool):
            raise ConfigError("normalize", self.normalize, "allowed: true or false")
        if self.measurement not in MEASUREMENTS:
            raise ConfigError("measurement", self.measurement, "allowed: one of " + ", ".join(MEASUREMENTS))

    @property
    def size(self) -> int:
        """Entries of the observation vector."""
        return self.preview + 7

    @property
    def row_size(self) -> int:
        """Entries of one row of :func:`reference_rows` (the observation's known part)."""
        return self.preview + 4

    def names(self) -> tuple[str, ...]:
        """A name per entry, in order."""
        return (("y_position", "y_velocity", "ref_position", "ref_velocity", "ref_force")
                + tuple(f"preview_{i}" for i in range(1, self.preview + 1)) + ("time_fraction", "last_command"))

    def as_dict(self) -> dict:
        return asdict(self)

    def signature(self) -> str:
        """16 hex digits identifying the layout: a policy runs only on the layout it was made for."""
        text = json.dumps({"names": self.names(), **self.as_dict()}, sort_keys=True)
        return hashlib.sha256(text.encode()).hexdigest()[:16]

    def steps(self, scenario) -> int:
        """M = control_period / sample period, or ConfigError."""
        dt = scenario.conventions.sample_period
        ratio = self.control_period / dt
        m = round(ratio)
        if m < 1 or abs(ratio - m) > 1e-9 * max(1.0, ratio):
            raise ConfigError("control_period", self.control_period,
                              f"allowed: a whole multiple of the sample period {dt:g} s")
        return m

    def check(self, scenario) -> int:
        """Refuse a layout that does not fit ``scenario``; returns M."""
        m = self.steps(scenario)
        t_final = scenario.reference_spec.t_final
        if self.preview * self.control_period > t_final:
            raise ConfigError("preview", self.preview,
                              f"allowed: at most {int(t_final / self.control_period)} samples "
                              f"(the preview {self.preview} x {self.control_period:g} s is longer than the "
                              f"grasp, {t_final:g} s)")
        if scenario.conventions.measurement != self.measurement:
            raise ConfigError("measurement", scenario.conventions.measurement,
                              f"allowed: {self.measurement} (the layout this policy was made for)")
        return m

    @classmethod
    def from_dict(cls, data: dict, field: str = "layout") -> "ObservationLayout":
        if not isinstance(data, dict):
            raise ConfigError(field, data, "allowed: a mapping of preview, control_period, normalize, measurement")
        unknown = sorted(set(data) - {"preview", "control_period", "normalize", "measurement"})
        if unknown:
            raise ConfigError(field, unknown[0], "allowed: preview, control_period, normalize, measurement")
        return cls(**data)


def scales(layout: ObservationLayout, scenario) -> tuple[float, float, float]:
    """(position [m], velocity [m/s], force [N]) scales of the observation: the belief's, or 1."""
    if not layout.normalize:
        return 1.0, 1.0, 1.0
    b = scenario.belief
    return float(b.max_position), float(b.max_velocity), float(scenario.tissue.peak_force)


def reference_rows(layout: ObservationLayout, scenario) -> np.ndarray:
    """(N, P + 4) float64: per sample k, the scaled x1r, x2r, u_r (belief), the preview, t_k / t_final."""
    m = layout.check(scenario)
    n = scenario.n_samples
    ref = scenario.reference_samples()
    belief = scenario.belief
    sx, sv, su = scales(layout, scenario)
    x1r = np.asarray(ref.x1r, dtype=float)
    ur = steady_input(x1r[:n], belief.alpha, belief.beta)  # Eq. 5 on the belief
    rows = np.empty((n, layout.row_size))
    rows[:, 0] = x1r[:n] / sx
    rows[:, 1] = np.asarray(ref.x2r[:n], dtype=float) / sv
    rows[:, 2] = ur / su
    k = np.arange(n)
    for i in range(1, layout.preview + 1):
        rows[:, 2 + i] = x1r[np.minimum(k + i * m, n)] / sx
    rows[:, 3 + layout.preview] = k * scenario.conventions.sample_period / scenario.reference_spec.t_final
    return rows


@register_jitable
def fill_observation(out, row, y1, y2, u_last, sx, sv, su):
    """Write the observation (``row.size + 3`` entries) into ``out`` from the sample's row of
    :func:`reference_rows`, the measurement (y1 [m], y2 [m/s], NaN if unmeasured) and the last
    command [N]."""
    out[0] = y1 / sx
    out[1] = 0.0 if y2 != y2 else y2 / sv  # y2 != y2: NaN, a position-only sensor
    for i in range(row.shape[0]):
        out[2 + i] = row[i]
    out[2 + row.shape[0]] = u_last / su
