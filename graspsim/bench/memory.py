"""Wall time, CPU time and peak memory of a whole ``graspsim`` command and its workers."""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
import time
from typing import Any

from graspsim.bench.timing import BenchFailed

MEMORY_SAMPLE_S = 0.2
"""Seconds between two readings of a command's memory (each costs ~3 ms of kernel time per 400 MiB)."""

def _process_memory(pid: int) -> tuple[float, float]:
    """(RSS, PSS) of one process in [MiB], from ``/proc/PID/smaps_rollup``.

    RSS counts every resident page the process maps, PSS divides each shared page by the
    number of processes mapping it. Without ``smaps_rollup`` (not Linux >= 4.14) PSS is
    reported equal to RSS (the upper figure).
    """
    import psutil

    try:
        with open(f"/proc/{pid}/smaps_rollup") as f:
            kb = {}
            for line in f:
                key, _, rest = line.partition(":")
                if key in ("Rss", "Pss"):
                    kb[key] = int(rest.split()[0])
        return kb["Rss"] / 1024, kb["Pss"] / 1024
    except (OSError, KeyError, ValueError):
        rss = psutil.Process(pid).memory_info().rss / 2**20
        return rss, rss

def tree_memory(pid: int) -> dict[str, Any]:
    """Resident memory of process ``pid`` and all its descendants now.

    ``rss_mib`` sums the processes' RSS: a page shared by several processes (the libraries
    that every worker maps: numpy, LLVM, CasADi) is counted once per process, so this is an
    upper figure (the one the bench has always reported). ``pss_mib`` sums PSS, which counts
    each shared page once in all (split among the processes mapping it): the memory the tree
    actually holds. ``processes`` gives each process's share (command line shortened).
    """
    import psutil

    try:
        root = psutil.Process(pid)
        procs = [root, *root.children(recursive=True)]
    except psutil.NoSuchProcess:
        return {"rss_mib": 0.0, "pss_mib": 0.0, "processes": []}
    rows = []
    for q in procs:
        try:
            rss, pss = _process_memory(q.pid)
            cmd = " ".join(q.cmdline())
        except (psutil.NoSuchProcess, psutil.AccessDenied):  # exited between listing and reading
            continue
        role = "command" if q.pid == pid else ("worker" if "multiprocessing" in cmd and "spawn_main" in cmd
                                                else "other")
        rows.append({"role": role, "rss_mib": round(rss, 1), "pss_mib": round(pss, 1), "cmd": cmd[-80:]})
    return {"rss_mib": sum(r["rss_mib"] for r in rows), "pss_mib": sum(r["pss_mib"] for r in rows),
            "processes": rows}

def measure_command(argv: list[str]) -> dict[str, Any]:
    """Wall time [s], exit code and peak resident memory of the whole process tree of ``graspsim argv``.

    The tree is read every :data:`MEMORY_SAMPLE_S`: ``peak_rss_mib`` is the largest sum of RSS,
    ``peak_pss_mib`` the largest sum of PSS (see :func:`tree_memory`), ``at_peak`` the processes
    at the RSS peak. ``cpu_s`` is the CPU time (user + system) of the whole tree (the command and
    the workers it waited for), ``load_average`` the machine's 1-min load at the start and the end:
    on a shared machine the wall time is an upper bound and the CPU time the steadier figure.

    Raises:
        BenchFailed: the command exited non-zero (its last line of stderr is in the message).
    """
    import resource

    load0 = os.getloadavg()[0]
    ru0 = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    with tempfile.TemporaryFile(mode="w+") as err:  # a file, not a pipe: a chatty child never blocks
        proc = subprocess.Popen([sys.executable, "-m", "graspsim", *argv], stdout=subprocess.DEVNULL, stderr=err)
        peak = {"rss_mib": 0.0, "pss_mib": 0.0, "processes": []}
        peak_pss = 0.0
        while proc.poll() is None:
            now = tree_memory(proc.pid)
            if now["rss_mib"] > peak["rss_mib"]:
                peak = now
            peak_pss = max(peak_pss, now["pss_mib"])
            time.sleep(MEMORY_SAMPLE_S)
        wall = time.perf_counter() - t0
        if proc.returncode != 0:
            err.seek(0)
            lines = [ln for ln in err.read().splitlines() if ln.strip()]
            raise BenchFailed(f"`graspsim {argv[0]}`",
                              f"exit code {proc.returncode}" + (f": {lines[-1].strip()}" if lines else ""))
    ru1 = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (ru1.ru_utime - ru0.ru_utime) + (ru1.ru_stime - ru0.ru_stime)
    return {"wall_s": wall, "cpu_s": cpu, "exit": proc.returncode, "peak_rss_mib": peak["rss_mib"],
            "peak_pss_mib": peak_pss, "at_peak": peak["processes"],
            "load_average": [load0, os.getloadavg()[0]]}

def command_cost(argv: list[str]) -> tuple[float, float, int]:
    """Wall time [s], peak resident memory of the whole process tree [MiB] (sum of RSS) and exit code
    of ``graspsim argv`` (:func:`measure_command`; raises :class:`BenchFailed` if it fails)."""
    m = measure_command(argv)
    return m["wall_s"], m["peak_rss_mib"], m["exit"]
