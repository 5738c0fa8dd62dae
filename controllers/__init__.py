"""The paper's controllers (Sec. IV) behind one interface, and a registry by name."""

from __future__ import annotations

from graspsim.controllers.core.base import CompiledLaw, Controller, available, make

__all__ = ["CompiledLaw", "Controller", "available", "make"]
