"""What a process keeps in memory: the open-loop NLP is built once per sweep,
dropped once solved, and freed pages go back to the OS. Numbers never change because of it.

The memory figures themselves (peak of ``reproduce`` and ``map``) are measured by ``graspsim bench``.
"""

from __future__ import annotations

import sys

import numpy as np
import psutil
import pytest

from graspsim import heap
from graspsim.controllers.optimal import olopt, transcription
from graspsim.experiments.store import ResultStore
from graspsim.experiments.sweep import (
    ControllerSpec,
    LocalExecutor,
    SweepPlan,
    deterministic,
    execute,
    open_loop_solutions,
    table,
)
from graspsim.presets import Conventions, Scenario
from graspsim.reference import ReferenceSpec

# A 2-s grasp at 1 ms with 20-ms holds: an open-loop NLP of 100 intervals, solved in well under a second.
SHORT = Scenario(
    reference_spec=ReferenceSpec(hold_start=0.5, hold_end=1.0, ramp_down_end=1.5, corner_width=0.1, t_final=2.0),
    conventions=Conventions(sample_period=1e-3),
)
OLOPT = ControllerSpec.of("olopt", control_interval=0.02)


def _open_loop_problems() -> set:
    """Keys of the built full-horizon (terminal 'fixed') problems in the structure cache."""
    def options(key):  # the structure key holds the TranscriptionOptions (transcription.structure_key)
        return next(x for x in key if isinstance(x, transcription.TranscriptionOptions))

    return {k for k in transcription._PROBLEMS if options(k).terminal == "fixed"}


def _plan(controllers=(OLOPT,)) -> SweepPlan:
    return SweepPlan(controllers=tuple(controllers), scenario=SHORT, cells=((0.0, 0.0), (5.0, 5.0)),
                     seeds=(0, 1), seeds_per_task=1)


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="malloc_trim is glibc's (Linux)")
def test_release_returns_freed_heap_pages():
    """100 MiB freed below a live block stays resident (glibc cannot shrink the heap's top); release() gives it back.

    Tolerance: half of the 100 MiB must leave the resident set (page rounding and malloc's own
    bookkeeping keep a few MiB; without malloc_trim the drop is ~0).
    """
    proc = psutil.Process()
    blocks = [bytearray(2000) for _ in range(50_000)]  # 2000 B > pymalloc's limit: glibc's heap
    pin = bytearray(2000)  # allocated above the blocks: the heap top stays in use
    high = proc.memory_info().rss
    del blocks
    assert heap.release()
    low = proc.memory_info().rss
    assert high - low > 50 * 2**20, f"resident {high / 2**20:.0f} -> {low / 2**20:.0f} MiB"
    del pin


def test_controller_drops_the_built_nlp_once_solved():
    """OLOPT caches its solution, so the built NLP (~140 MiB at the paper's 2000 intervals) must not stay."""
    olopt.clear_cache()
    before = _open_loop_problems()
    c = OLOPT.make()
    c.reset(SHORT)
    assert c.info()["solver"]["cached"] is False  # it did solve
    assert _open_loop_problems() == before
    # solve_open_loop itself still keeps it by default (repeated solves of one structure)
    olopt.solve_open_loop(SHORT, options=transcription.TranscriptionOptions(control_interval=0.02, terminal="fixed"))
    assert len(_open_loop_problems() - before) == 1
    transcription._PROBLEMS.clear()
    transcription._BOUND.clear()


def test_sweep_hands_the_solution_to_workers_unchanged():
    """The solution solved once by the sweep, given to a process with an empty cache, makes that
    process's OLOPT run without solving, on exactly the table an own solve gives."""
    olopt.clear_cache()
    own = OLOPT.make()
    own.reset(SHORT.with_noise(5.0, 5.0, 3))
    own_table = own.compiled(0, 0.0, (0.0, 0.0)).table.copy()

    olopt.clear_cache()
    init = open_loop_solutions(_plan().tasks())
    assert init is not None
    fn, args = init
    olopt.clear_cache()  # as in a fresh worker
    fn(*args)
    worker = OLOPT.make()
    worker.reset(SHORT.with_noise(5.0, 5.0, 3))  # noise and seed do not enter the open-loop plan
    assert worker.info()["solver"]["cached"] is True
    np.testing.assert_array_equal(worker.compiled(0, 0.0, (0.0, 0.0)).table, own_table)
    assert open_loop_solutions(_plan((ControllerSpec("pid"),)).tasks()) is None  # nothing to solve


def test_pool_with_handed_solutions_equals_in_process(tmp_path):
    """The spawned workers get the solution through the pool's initializer: same records, exactly."""
    plan = _plan((OLOPT, ControllerSpec("fldb")))

    def rows(name, executor):
        olopt.clear_cache()
        with ResultStore(tmp_path / f"{name}.sqlite", plan.config()) as st:
            execute(plan, st, executor, progress=False)
            return [deterministic(r) for r in table(plan, st)]

    pool = rows("pool", LocalExecutor(2))
    assert len(pool) == plan.n_runs and all(r["status"] == "ok" for r in pool)
    assert pool == rows("inproc", LocalExecutor(1))


def test_structure_cache_is_bounded_over_a_tissue_sweep():
    """A sweep over the truth meets a new NLP structure per cell (rho of Eq. 25 follows the truth):
    the cache keeps the :data:`transcription._PROBLEMS_MAX` latest, their bound views with them,
    and a problem asked for again after eviction is rebuilt to the same numbers."""
    from graspsim.experiments import mismatch

    transcription._PROBLEMS.clear()
    transcription._BOUND.clear()
    opts = transcription.TranscriptionOptions(control_interval=0.02)
    cells = [mismatch.cell_scenario(SHORT, a, 1.0) for a in np.geomspace(0.33, 3, transcription._PROBLEMS_MAX + 3)]
    first = None
    for sc in cells:
        pr = transcription.problem(sc.belief, sc.task_weights, 10, opts)
        first = first or (pr, sc)
        assert len(transcription._PROBLEMS) <= transcription._PROBLEMS_MAX
        assert {v[0] for v in transcription._BOUND} <= set(transcription._PROBLEMS)
    pr0, sc0 = first
    assert transcription.structure_key(sc0.belief, sc0.task_weights, 10, opts) not in transcription._PROBLEMS
    again = transcription.problem(sc0.belief, sc0.task_weights, 10, opts)
    assert again is not pr0  # rebuilt
    x0, ref = np.zeros(2), again.reference_samples(sc0.belief_reference, 0.0)
    a, b = pr0.solve(x0, ref), again.solve(x0, ref)
    assert a.objective == b.objective  # the same NLP, the same IPOPT iterations: bit for bit
    transcription._PROBLEMS.clear()
    transcription._BOUND.clear()
