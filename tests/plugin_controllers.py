"""External controllers for the plugin tests: one that follows the protocol exactly, and one for
each way a controller can misbehave. Importable as ``plugin_controllers`` (the tests folder is on
the path of the tests and, through PYTHONPATH, of the commands they start)."""

import time

import numpy as np


class Delegate:
    """The built-in feedforward behind the public protocol: act(t, y) -> force, no sample index."""

    def __init__(self, gain: float = 1.0) -> None:
        self.gain = gain

    def reset(self, scenario) -> None:
        from graspsim.controllers import make

        self.inner = make("feedforward")
        self.inner.reset(scenario)
        self.dt = scenario.conventions.sample_period
        self.calls = 0

    def act(self, t, y):
        self.calls += 1
        return self.gain * self.inner.act(int(round(t / self.dt)), t, y)

    def info(self):
        return {"calls": self.calls, "gain": self.gain}


class Learner(Delegate):
    """A "learner" whose known-model twin is itself with the gain fixed at 1 (learning off)."""

    def known_model_twin(self):
        return Delegate(gain=1.0)


class Compiled(Delegate):
    """The same, also offering the feedforward's compiled law (the fast path)."""

    has_compiled = True

    def compiled(self, t, y):
        return self.inner.compiled(int(round(t / self.dt)), t, y)


class ReturnsNaN(Delegate):
    def act(self, t, y):
        return float("nan") if t > 0.5 else super().act(t, y)


class Raises(Delegate):
    def act(self, t, y):
        if t > 0.5:
            raise RuntimeError("lost the tissue")
        return super().act(t, y)


class WrongShape(Delegate):
    def act(self, t, y):
        return np.array([1.0, 2.0])


class Sleeps(Delegate):
    """Slow at every call after 0.1 s: a run takes far longer than any time limit of the tests."""

    def act(self, t, y):
        if t > 0.1:
            time.sleep(0.01)
        return super().act(t, y)


class HangsInReset(Delegate):
    """Never returns from reset (a loop in Python: only the sweep's alarm stops it)."""

    def reset(self, scenario):
        while True:
            pass


class NaNOnSoftTissue(Delegate):
    """NaN where the task's hold is deeper than 60 mm (soft tissue), the feedforward elsewhere."""

    def reset(self, scenario):
        super().reset(scenario)
        self.soft = scenario.reference.hold_position > 0.06

    def act(self, t, y):
        return float("nan") if self.soft else super().act(t, y)


class NoAct:
    def reset(self, scenario):
        pass
