"""The benchmark's clock: medians after a warm-up, a failed run as an error, the machine it ran on.

Machines are noisy: compare ratios measured in the same run, never absolute times across runs.
Every figure is the median of ``repeats`` timings after one warm-up run (which pays numba's
compile or cache load and any solver build).
"""

from __future__ import annotations

import os
import platform
import time
from typing import Any, Callable

import numpy as np

from graspsim.errors import GraspsimError
from graspsim.reference import ReferenceSpec

QUICK_REFERENCE = ReferenceSpec(hold_start=0.5, hold_end=1.0, ramp_down_end=1.5, corner_width=0.1, t_final=2.0)
"""--quick: a 2-s grasp, a tenth of the paper's steps (checks the shape of the output only)."""

FEEDBACK = ("pid", "fldb")

class BenchFailed(GraspsimError, RuntimeError):
    """A run or command that the benchmark times failed: no figure is reported for a broken run."""

    def __init__(self, what: str, reason: str) -> None:
        self.what = what
        self.reason = reason
        super().__init__(f"bench: {what} failed: {reason}; no figures reported")

def _median_time(fn: Callable[[], Any], repeats: int, what: str = "a timed run") -> float:
    """Median seconds of ``repeats`` calls after one warm-up; a call that raises is :class:`BenchFailed`."""
    try:
        fn()  # warm-up: compile, cache load, solver build
        times = []
        for _ in range(repeats):
            t0 = time.perf_counter()
            fn()
            times.append(time.perf_counter() - t0)
    except BenchFailed:
        raise
    except Exception as exc:  # any failure of the timed code: name it, never time a broken run
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else ""
        raise BenchFailed(what, f"{type(exc).__name__}: {first}") from exc
    return float(np.median(times))

def _check_records(records, what: str) -> None:
    """Sweep records of a timed batch must all have finished (status ok)."""
    bad = [r for r in records if r.get("status") != "ok"]
    if bad:
        r = bad[0]
        raise BenchFailed(what, f"{len(bad)} of {len(records)} runs did not finish "
                                f"(seed {r.get('seed')}: {r.get('status')}: {r.get('message')})")

def machine() -> dict[str, Any]:
    info = {"cpu_count": os.cpu_count(), "platform": platform.platform(), "python": platform.python_version(),
            "processor": platform.processor() or platform.machine()}
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    info["cpu"] = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    return info


REFERENCE_FLOOR_S = 0.83
"""The bare ``mj_step`` run (20 s at 0.1 ms) of the machine on which the speed targets were set."""

TARGETS = {"map_wall_s": 120.0, "mpc_solve_ms.median": 1.5, "mpc_rti_solve_ms.p99": 0.5, "mpc_1ms_run_wall_s": 10.0}
"""Speed targets on the reference machine (:data:`REFERENCE_FLOOR_S`), in each figure's own unit;
on another machine each is scaled by its ``mj_step`` floor over the reference's."""

_UNITS = {"_s": 1.0, "_ms": 1e-3, "_us": 1e-6}
_NOT_TIMINGS = {"t_final_s", "sample_period_s", "mpc_applied_horizon_s", "target_wall_s", "applied_horizon_s",
                "memory_sample_s", "mujoco_step_floor_run_s", "ode_step_floor_run_s"}


def _unit(name: str) -> float | None:
    if name.endswith("_per_s"):  # a rate, not a duration
        return None
    return next((f for sfx, f in _UNITS.items() if name.endswith(sfx)), None)


def timings(report: dict[str, Any]) -> dict[str, float]:
    """Every timing of a bench report in seconds, by dotted path: the numbers under a key named
    ``*_s``, ``*_ms`` or ``*_us`` (a dict of them: each entry, ``mpc_solve_ms.median``), but the
    durations that are settings (the grasp's length, the sample period), rates (``*_per_s``) and
    the floors themselves."""
    out: dict[str, float] = {}
    for key, value in report.items():
        unit = _unit(key)
        if unit is None or key in _NOT_TIMINGS:
            continue
        if isinstance(value, dict):
            for sub, v in value.items():
                # an entry with its own unit is another quantity (a setting, a target), not this timing
                if isinstance(v, (int, float)) and not isinstance(v, bool) and _unit(sub) is None \
                        and sub not in _NOT_TIMINGS and not sub.startswith(("n_", "cost_", "plan_", "qp_", "target")):
                    out[f"{key}.{sub}"] = float(v) * unit
        elif isinstance(value, (int, float)) and not isinstance(value, bool):
            out[key] = float(value) * unit
    return out


def over_floors(report: dict[str, Any]) -> dict[str, Any]:
    """Each timing beside the machine's floors of the same run, as ratios that travel between
    machines: ``{path: {"s": seconds, "over_mj_step": t / mj_step floor, "over_ode_rk4": t / RK4
    floor}}``, and the speed targets scaled by this machine's ``mj_step`` floor
    (:data:`TARGETS`): ``{path: {"value", "target", "met"}}`` in the figure's unit."""
    mj, rk4 = report["mujoco_step_floor_run_s"], report["ode_step_floor_run_s"]
    ratios = {path: {"s": t, "over_mj_step": t / mj, "over_ode_rk4": t / rk4} for path, t in timings(report).items()}
    scale = mj / REFERENCE_FLOOR_S
    targets = {}
    for path, target in TARGETS.items():
        key, _, sub = path.partition(".")
        value = report.get(key)
        value = value.get(sub) if sub and isinstance(value, dict) else value
        if isinstance(value, (int, float)):
            targets[path] = {"value": float(value), "target": target * scale, "met": bool(value <= target * scale)}
    return {"floors_s": {"mj_step": mj, "ode_rk4": rk4}, "reference_mj_step_s": REFERENCE_FLOOR_S,
            "ratios": ratios, "targets": targets}
