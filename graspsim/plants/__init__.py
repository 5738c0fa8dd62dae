"""The grasp plant on two backends behind one interface: ``ode`` and ``mujoco``."""

from __future__ import annotations

from graspsim.errors import ConfigError
from graspsim.plants.base import PlantBackend

BACKENDS = ("ode", "mujoco")


def make_plant(backend: str, scenario, **options) -> PlantBackend:
    """A plant for ``scenario`` on the named backend."""
    if backend == "ode":
        from graspsim.plants.ode import OdePlant

        return OdePlant(scenario, **options)
    if backend == "mujoco":
        from graspsim.plants.mujoco import MujocoPlant

        return MujocoPlant(scenario, **options)
    raise ConfigError("backend", backend, "allowed: one of " + ", ".join(BACKENDS))


__all__ = ["BACKENDS", "PlantBackend", "make_plant"]
