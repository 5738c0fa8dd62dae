"""Signals between a sweep and its pool's workers: nobody computes for a process that is gone.

* In the parent, :func:`interrupt_on_sigterm` turns SIGTERM into Ctrl-C while a pool runs, so
  the executor's ``finally`` stops the workers (SIGTERM's default would end the parent alone).
* In each worker, :func:`watch_parent` makes the worker exit within :data:`POLL_S` seconds of
  its parent's death, even by SIGKILL, which no handler sees: on Linux the kernel sends the
  worker SIGTERM as its parent dies (``prctl(PR_SET_PDEATHSIG)``), and everywhere a daemon
  thread polls whether the parent still lives and ends the worker if not.
"""

from __future__ import annotations

import os
import signal
import sys
import threading
from typing import Callable

POLL_S = 1.0
"""Seconds between two checks of the worker's watch thread that its parent lives."""

_PR_SET_PDEATHSIG = 1
"""``prctl`` option: the signal this process gets when its parent thread dies (linux/prctl.h)."""


def interrupt_on_sigterm() -> Callable[[], None]:
    """SIGTERM as Ctrl-C while a pool runs (the caller's ``finally`` then stops the workers; SIGTERM's
    default would end this process alone and leave them computing); returns the undo."""
    if threading.current_thread() is not threading.main_thread():
        return lambda: None

    def handler(signum, frame):
        raise KeyboardInterrupt(f"signal {signum}")

    old = signal.signal(signal.SIGTERM, handler)
    return lambda: signal.signal(signal.SIGTERM, old)


def set_parent_death_signal(signum: int = signal.SIGTERM) -> bool:
    """Ask the kernel to send ``signum`` to this process when its parent dies (Linux only);
    True if the request was accepted."""
    if not sys.platform.startswith("linux"):
        return False
    import ctypes

    try:
        libc = ctypes.CDLL(None, use_errno=True)
        return libc.prctl(_PR_SET_PDEATHSIG, int(signum), 0, 0, 0) == 0
    except (OSError, AttributeError):
        return False


def parent_alive(parent: int) -> bool:
    """Whether process ``parent`` is still this process's parent and alive."""
    if os.getppid() != parent:  # re-parented (POSIX): the parent is gone
        return False
    import psutil

    try:
        return psutil.Process(parent).status() != psutil.STATUS_ZOMBIE
    except psutil.Error:
        return False


def _exit_when_orphaned(parent: int, poll_s: float) -> None:
    stop = threading.Event()
    while not stop.wait(poll_s):
        if not parent_alive(parent):
            os._exit(1)  # nothing to save: the parent that would store the records is gone


def watch_parent(parent: int, poll_s: float = POLL_S) -> None:
    """In a worker: exit when process ``parent`` dies (see the module docstring).

    The parent may die between the worker's start and this call, before the kernel's watch is
    set; so the parent is checked once after setting it, and the worker exits at once if it is gone.
    """
    set_parent_death_signal(signal.SIGTERM)
    if not parent_alive(parent):
        os._exit(1)
    threading.Thread(target=_exit_when_orphaned, args=(parent, poll_s), name="graspsim-parent-watch",
                     daemon=True).start()


def worker_init(parent: int, init: tuple[Callable, tuple] | None) -> None:
    """A pool worker's initializer: :func:`watch_parent`, then ``init = (f, args)``'s ``f(*args)``."""
    watch_parent(parent)
    if init is not None:
        init[0](*init[1])
