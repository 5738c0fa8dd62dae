"""``graspsim bench`` refuses to report figures of a run that failed: non-zero exit, one clear line."""

from __future__ import annotations

import pytest

from graspsim import bench
from graspsim.cli import main
from graspsim.errors import SimulationDiverged


def test_bench_quick_fails_when_a_timed_run_fails(monkeypatch, capsys, tmp_path):
    """A failure injected into one sub-run (pid on MuJoCo) of ``bench --quick`` stops the bench.

    The runs before it are real; the failing one raises as a diverging run would. Exit 1, one
    line naming the sub-run and the error, no JSON printed, the --out file never written.
    """
    real_run = bench.run
    calls = []

    def failing_run(controller, scenario, **kw):
        calls.append((controller.name, kw.get("backend")))
        if controller.name == "pid" and kw.get("backend") == "mujoco":
            raise SimulationDiverged(0.25, (2.0, -3.0), "injected failure")
        return real_run(controller, scenario, **kw)

    monkeypatch.setattr(bench, "run", failing_run)
    out = tmp_path / "bench.json"
    assert main(["bench", "--quick", "--skip-commands", "--out", str(out)]) == 1
    captured = capsys.readouterr()
    lines = [ln for ln in captured.err.splitlines() if ln.strip()]
    assert len(lines) == 1, captured.err
    assert "bench: pid on mujoco failed: SimulationDiverged: simulation diverged at t=0.25 s" in lines[0]
    assert "injected failure" in lines[0]
    assert captured.out == ""
    assert not out.exists()
    assert ("feedforward", "mujoco") in calls and calls[-1] == ("pid", "mujoco")  # stopped at the failure


def test_a_failing_timed_command_fails_the_bench():
    """`reproduce` and `map` are timed as subprocesses: a non-zero exit is a failure, with its message."""
    with pytest.raises(bench.BenchFailed) as exc:
        bench.command_cost(["run", "--controller", "nope"])
    msg = str(exc.value)
    assert "`graspsim run` failed: exit code 2" in msg and "--controller: got 'nope'" in msg


def test_a_batch_with_an_unfinished_run_fails_the_bench(monkeypatch, short):
    """Batch rates count only finished runs: one diverged seed fails the bench, naming it."""

    def one_diverged(spec, scenario, seeds, **kw):
        return [{"seed": s, "status": "diverged" if s == 2 else "ok", "message": "runaway" if s == 2 else ""}
                for s in seeds]

    monkeypatch.setattr(bench, "run_seeds", one_diverged)
    with pytest.raises(bench.BenchFailed, match=r"batch of pid on 1 worker\(s\) failed: 1 of 4 runs did not finish "
                                                r"\(seed 2: diverged: runaway\)"):
        bench.batch_rates(short, n_seeds=4)
