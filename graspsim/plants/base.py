"""The plant interface: advance one sample period under a held force, report the state."""

from __future__ import annotations

import abc

import numpy as np


class PlantBackend(abc.ABC):
    """A jaw on tissue. The force is held over each sample period of ``substeps`` physics steps.

    The actuator limit (+-peak force) is the plant's: :meth:`step` returns the
    force actually applied.
    """

    name: str = "plant"

    @abc.abstractmethod
    def reset(self, x0: tuple[float, float] = (0.0, 0.0)) -> None:
        """Put the jaw at position x0[0] [m] with velocity x0[1] [m/s], time 0."""

    @abc.abstractmethod
    def step(self, force: float) -> float:
        """Hold ``force`` [N] (before the actuator limit) for one sample period; return the applied force."""

    @property
    @abc.abstractmethod
    def state(self) -> np.ndarray:
        """(x1 [m], x2 [m/s]) now, a new array."""

    @abc.abstractmethod
    def compiled_step(self):
        """``(kind, plant, x)`` for the compiled loop: which sample step of :mod:`graspsim.fastloop`
        drives this plant (``"ode"`` or ``"mujoco"``), its argument tuple, and the state array
        (2,) that the loop advances in place."""

    def close(self) -> None:
        """Release what the plant holds (callbacks, models)."""

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        self.close()
