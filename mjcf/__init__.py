"""The grasper's MJCF, shipped as package data of ``graspsim.mjcf`` (found by ``importlib.resources``)."""
