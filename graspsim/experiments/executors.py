"""Executors of a sweep's tasks: the same task function, the same records, wherever they run.

* :class:`LocalExecutor`: in this process (1 worker) or a ``spawn`` process pool whose workers
  exit with their parent (:func:`graspsim.experiments.signals.watch_parent`);
* :class:`DaskExecutor`: a ``dask.distributed`` scheduler at an address (the optional extra
  ``pip install "graspsim[dask]"``, imported only here). The workers must be able to import
  ``graspsim``.
"""

from __future__ import annotations

import os
from contextlib import contextmanager
from typing import Any, Callable, Iterator, Sequence

from graspsim.environ import environ
from graspsim.errors import ConfigError
from graspsim.experiments.plan import Task
from graspsim.experiments.signals import interrupt_on_sigterm, worker_init

DASK_EXTRA = 'pip install "graspsim[dask]"'
"""How to install what :class:`DaskExecutor` needs."""


class LocalExecutor:
    """Tasks in this process (``workers = 1``) or in a pool of ``spawn``\\ ed processes."""

    def __init__(self, workers: int | None = None) -> None:
        self.workers = int(workers or os.cpu_count() or 1)
        if self.workers < 1:
            raise ConfigError("--workers", workers, "allowed: an integer >= 1")

    def describe(self) -> dict[str, Any]:
        return {"executor": "local", "workers": self.workers}

    def imap_unordered(self, fn: Callable[[Task], list[dict]], tasks: Sequence[Task],
                       init: tuple[Callable, tuple] | None = None) -> Iterator[list[dict]]:
        """``fn`` of each task, in order of completion; ``init = (f, args)`` runs ``f(*args)`` once in
        each worker process before its first task (in this process, the caller has its state already)."""
        if self.workers == 1 or len(tasks) <= 1:
            for t in tasks:
                yield fn(t)
            return
        import multiprocessing
        from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait

        ctx = multiprocessing.get_context("spawn")
        with worker_threads(self.workers):  # the workers' environment, while they start and run
            # every worker exits with this process, even if it is killed (SIGKILL runs no finally)
            pool = ProcessPoolExecutor(max_workers=min(self.workers, len(tasks)), mp_context=ctx,
                                       initializer=worker_init, initargs=(os.getpid(), init))
            finished_all = False
            on_term = interrupt_on_sigterm()
            try:
                # Keep a bounded number of tasks in flight: memory stays flat however large the sweep.
                pending = iter(tasks)
                running = set()
                for t in pending:
                    running.add(pool.submit(fn, t))
                    if len(running) >= 4 * self.workers:
                        break
                while running:
                    finished, running = wait(running, return_when=FIRST_COMPLETED)
                    for f in finished:
                        for t in pending:
                            running.add(pool.submit(fn, t))
                            break
                        yield f.result()
                finished_all = True
            finally:
                # Done: wait for the idle workers to exit, so that their memory is given back before
                # the caller goes on (reproduce re-runs traces in this process). Interrupted: do not
                # wait, and stop the workers' running tasks (their records are lost, the finished kept).
                if not finished_all:
                    for proc in multiprocessing.active_children():
                        proc.terminate()
                pool.shutdown(wait=finished_all, cancel_futures=not finished_all)
                on_term()

    def close(self) -> None:
        pass


THREAD_VARIABLES = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")
"""The thread pools of the BLAS a worker's numpy and scipy load (OpenBLAS, OpenMP, MKL)."""


@contextmanager
def worker_threads(workers: int):
    """Each worker process started within the block gets ``cpu_count // workers`` (>= 1) BLAS threads,
    as loky's workers do: the workers already use every core, and an OpenBLAS thread pool of its own
    spins between calls (measured: an OLOPT run's 21 ms of work cost 41 ms of CPU with two threads,
    21 ms with one; the same numbers). A variable the user set is left as it is."""
    n = str(max(1, (os.cpu_count() or 1) // max(1, workers)))
    with environ({v: n for v in THREAD_VARIABLES if v not in os.environ}):
        yield


def _distributed(address: str):
    """The ``distributed`` module, or ConfigError naming ``--scheduler`` and the extra to install."""
    try:
        import distributed
    except ImportError as exc:
        raise ConfigError("--scheduler", address,
                          f"allowed: with the dask extra installed ({DASK_EXTRA}; {exc})") from None
    return distributed


class DaskExecutor:
    """Tasks on a ``dask.distributed`` scheduler at ``address`` (``tcp://HOST:PORT``)."""

    def __init__(self, address: str, *, timeout: float = 10.0) -> None:
        Client = _distributed(address).Client
        self.address = address
        try:
            self.client = Client(address, timeout=timeout, set_as_default=False)
        except (OSError, TimeoutError, ValueError) as exc:
            raise ConfigError(
                "--scheduler", address, f"allowed: the address of a running dask scheduler, tcp://HOST:PORT ({exc})"
            ) from None

    def describe(self) -> dict[str, Any]:
        return {"executor": "dask", "scheduler": self.address, "workers": len(self.client.scheduler_info()["workers"])}

    def imap_unordered(self, fn, tasks: Sequence[Task], init: tuple[Callable, tuple] | None = None
                       ) -> Iterator[list[dict]]:
        """``fn`` of each task, in order of completion; ``init = (f, args)`` runs ``f(*args)`` on each
        worker connected now (a worker that joins later does without: ``init`` only saves work)."""
        from distributed import as_completed

        if not tasks:
            return
        if init is not None:
            self.client.run(init[0], *init[1])
        futures = self.client.map(fn, list(tasks), pure=False)
        try:
            for fut in as_completed(futures, loop=self.client.loop):
                result = fut.result()
                fut.release()
                yield result
        finally:
            self.client.cancel([f for f in futures if not f.done()])

    def close(self) -> None:
        self.client.close()


def make_executor(*, workers: int | None = None, scheduler: str | None = None):
    """A :class:`DaskExecutor` if ``scheduler`` is given, else a :class:`LocalExecutor`."""
    if scheduler:
        return DaskExecutor(scheduler)
    return LocalExecutor(workers)


