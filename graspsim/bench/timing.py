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
