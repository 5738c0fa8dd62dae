"""Tuning: the particle swarm (:mod:`graspsim.tuning.pso`, a pure optimizer) and the PID
tuning of Sec. IV-A that it drives (:mod:`graspsim.tuning.pid`, closed loops on the runner)."""

from __future__ import annotations

from graspsim.tuning.pid import PIDCost, TuningResult, compare_pso_grid, grid_search_pid, tune_pid

__all__ = ["PIDCost", "TuningResult", "compare_pso_grid", "grid_search_pid", "tune_pid"]
