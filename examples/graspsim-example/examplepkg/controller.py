"""PD feedback around the feedforward of Eq. 1, written against graspsim's public controller protocol.

A controller is a class with ``reset(scenario)`` and ``act(t, y) -> force [N]``; its keyword
arguments are its options (``--set kp=3000``, ``example-pd@kd=80``).
"""

import numpy as np


class PDFeedforward:
    def __init__(self, kp: float = 2000.0, kd: float = 100.0) -> None:
        if kp < 0 or kd < 0:
            raise ValueError(f"kp, kd: got {kp}, {kd}; allowed: gains >= 0")
        self.kp, self.kd = kp, kd

    def reset(self, scenario) -> None:
        dt = scenario.conventions.sample_period
        t = np.arange(scenario.n_samples + 1) * dt
        ref = scenario.belief_reference  # the reference, with u_r on the controller's belief
        jaw = scenario.belief
        x1r, x2r, acc = ref.evaluate(t)
        self.dt, self.x1r, self.x2r = dt, x1r, x2r
        self.u_ff = jaw.mass * acc + jaw.damping * x2r + ref.steady_input(t)  # Eq. 1 along x_r
        self.last = None

    def act(self, t: float, y) -> float:
        k = min(int(round(t / self.dt)), len(self.x1r) - 1)
        p = y[0]
        v = y[1] if np.isfinite(y[1]) else (0.0 if self.last is None else (p - self.last) / self.dt)
        self.last = p
        return self.u_ff[k] + self.kp * (self.x1r[k] - p) + self.kd * (self.x2r[k] - v)

    def info(self) -> dict:
        return {"kp": self.kp, "kd": self.kd}
