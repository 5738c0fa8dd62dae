"""What one closed-loop run needs in memory, checked before any work.

A run allocates arrays of one value per sample (:func:`graspsim.runner.run`):
time, true state, reference, measurement, commanded, applied and reference
force, the three noise streams, the controller's table and the cost's
temporaries. Measured with ``tracemalloc`` on the paper's 200 000 samples, the
peak is 150-220 B per sample for every controller on either backend, writing
``trajectory.csv`` included; :data:`BYTES_PER_SAMPLE` rounds that up. A run whose
samples would not fit in the memory available now is refused with the size it
would need, instead of ending in a ``MemoryError`` half-way.
"""

from __future__ import annotations

from graspsim.errors import ConfigError

BYTES_PER_SAMPLE = 256
"""Upper bound of the memory one run holds per sample, in [B] (measured peak: 150-220 B)."""


def run_bytes(n_samples: int) -> int:
    """Memory in [B] one run of ``n_samples`` sample periods needs (an upper bound)."""
    return int(n_samples) * BYTES_PER_SAMPLE


def available_bytes() -> int:
    """Memory the system can give a new process now, in [B] (``psutil.virtual_memory().available``)."""
    import psutil

    return int(psutil.virtual_memory().available)


def _size(n_bytes: float) -> str:
    for unit, scale in (("TB", 1e12), ("GB", 1e9), ("MB", 1e6)):
        if n_bytes >= scale:
            return f"{n_bytes / scale:.3g} {unit}"
    return f"{n_bytes / 1e3:.3g} kB"


def check_run_fits(scenario, *, available: int | None = None) -> None:
    """Refuse a scenario whose run cannot fit in memory, naming the size it would need.

    Raises:
        ConfigError: ``sample_period``, with the number of samples, the memory they
            need and the memory available.
    """
    n = scenario.n_samples
    need = run_bytes(n)
    have = available_bytes() if available is None else int(available)
    if need > have:
        t_final = scenario.reference_spec.t_final
        dt = scenario.conventions.sample_period
        shortest = t_final * BYTES_PER_SAMPLE / max(have, 1)
        raise ConfigError(
            "sample_period",
            dt,
            f"allowed: a run that fits in memory: t_final = {t_final:g} s at this period is {n:.3g} samples, "
            f"which need about {_size(need)} ({BYTES_PER_SAMPLE} B each), and {_size(have)} are available "
            f"(here: a period >= {shortest:.2g} s, or a shorter t_final)",
        )
