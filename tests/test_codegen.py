"""The RTI step as compiled C (controllers/optimal/codegen.py) against CasADi's virtual machine.

The truth is the virtual machine's evaluation of the same functions: the generated C is its
instruction sequence in the same order, compiled without reassociation or fused multiply-add,
so every output must be equal to the bit (tolerance 0). The problems are MPC's with a 0.1-s
horizon (10 intervals), whose C compiles in a few seconds; the paper's 100-interval problem is
the same code, measured by ``graspsim bench``.
"""

from __future__ import annotations

import os

import casadi as ca
import numpy as np
import pytest

from graspsim.controllers import make
from graspsim.controllers.optimal import codegen, rti
from graspsim.controllers.optimal.rti import RTISolver
from graspsim.controllers.optimal.transcription import TranscriptionOptions, problem
from graspsim.errors import ConfigError
from graspsim.presets import Conventions, Scenario
from graspsim.reference import ReferenceSpec
from graspsim.runner import run

pytestmark = pytest.mark.skipif(codegen.compiler() is None, reason="no C compiler ($CC or cc)")

SHORT = ReferenceSpec(hold_start=0.5, hold_end=1.5, ramp_down_end=2.0, corner_width=0.15, t_final=3.0)
COARSE = Conventions(sample_period=1e-3)
K = 10
"""Intervals of the test problems (t_p = 0.1 s at h = 10 ms)."""


@pytest.fixture(scope="module")
def setup():
    """MPC's problem on 10 intervals, solved at t = 0.3 s from rest behind the reference, and the
    point one interval on (with an estimate error) to step from."""
    sc = Scenario()
    pr = problem(sc.tissue, sc.weights, K, TranscriptionOptions(solver="fatrop", warm_start=True))
    table = pr.reference_table(sc.reference, 60)
    first = pr.solve((0.0, 0.0), table[30:30 + K], t0=0.30)
    x0 = first.x_mesh[1] + np.array([1e-4, 1e-3])
    return pr, table[31:31 + K], x0, pr.shift(first.raw, 1)


@pytest.mark.parametrize("qp_solver", ["riccati", "hpipm"])
def test_compiled_step_equals_the_virtual_machine_to_the_bit(setup, qp_solver):
    """One RTI step, prepared and fed back, by the virtual machine and by the compiled C: the
    preparation's outputs, the step and its multipliers are the same numbers (tolerance 0)."""
    pr, ref, x0, start = setup
    vm = RTISolver(pr, qp_solver=qp_solver)
    cc = RTISolver(pr, qp_solver=qp_solver, codegen="c")
    prep = "ric_prep" if qp_solver == "riccati" else "cprep"
    assert isinstance(cc.function(prep), ca.Function) and cc.function(prep) is not vm.function(prep)
    sols = []
    for solver in (vm, cc):
        solver.prepare(ref, start=start, x0_guess=x0)
        out = [o.copy() for o in getattr(solver._state(), prep).out]
        sols.append((out, solver.feedback(x0, t0=0.31)))
    (out_vm, a), (out_c, b) = sols
    assert a.stats["qp"] == b.stats["qp"] == qp_solver
    assert np.max(np.abs(b.raw["x"] - np.array(start["x"]))) > 1e-4  # a real step
    for u, v in zip(out_vm, out_c):
        np.testing.assert_array_equal(u, v)
    for key in ("x", "lam_g", "lam_x"):
        np.testing.assert_array_equal(a.raw[key], b.raw[key])
    assert a.objective == b.objective


def test_closed_loop_is_the_same_with_compiled_c():
    """``mpc_rti`` over a 3-s grasp at 1 kHz under noise: the same forces and J to the bit."""
    sc = Scenario(reference_spec=SHORT, conventions=COARSE).with_noise(5.0, 5.0, seed=2)
    a = run(make("mpc_rti", prediction_horizon=0.1), sc)
    b = run(make("mpc_rti", prediction_horizon=0.1, codegen="c"), sc)
    assert a.controller_info["codegen"] == "off" and b.controller_info["codegen"] == "c"
    assert b.controller_info["n_solves"] == 3000 and b.controller_info["rti_fallbacks"] == 0
    np.testing.assert_array_equal(a.u_cmd, b.u_cmd)
    assert a.cost.total == b.cost.total


@pytest.mark.parametrize("solver", ["fatrop", "ipopt"])
def test_nlp_solver_with_compiled_functions_gives_the_same_solution_to_the_bit(setup, solver):
    """The NLP solver with its functions compiled (``TranscriptionOptions.codegen="c"``) evaluates
    them as machine code (the solver's own functions are the compiled libraries), and iterates to the
    very same x, multipliers and objective as with the virtual machine's (tolerance 0)."""
    pr, ref, x0, start = setup
    sc = Scenario()
    sols = []
    for cg in ("off", "c"):
        p = problem(sc.tissue, sc.weights, K, TranscriptionOptions(solver=solver, warm_start=True, codegen=cg))
        names = p.solver.get_function()
        assert {"nlp_f", "nlp_g", "nlp_hess_l", "nlp_jac_g"} <= set(names)
        kinds = {p.solver.get_function(n).class_name() for n in names}
        assert kinds == ({"External"} if cg == "c" else {"SXFunction"})
        sols.append(p.solve(x0, ref, t0=0.31, start=start))
    a, b = sols
    assert a.stats["iterations"] == b.stats["iterations"] >= 1
    for key in ("x", "lam_g", "lam_x"):
        np.testing.assert_array_equal(np.asarray(a.raw[key]), np.asarray(b.raw[key]))
    assert a.objective == b.objective


def test_converged_mpc_closed_loop_is_the_same_with_compiled_c():
    """MPC re-planning every 10 ms to convergence (fatrop, warm) over a 3-s grasp under noise: the
    same forces, solver iterations and J to the bit with the NLP's functions compiled."""
    sc = Scenario(reference_spec=SHORT, conventions=COARSE).with_noise(5.0, 5.0, seed=3)
    a, b = (make("mpc", prediction_horizon=0.1, applied_horizon=0.01, codegen=cg) for cg in ("off", "c"))
    ra, rb = run(a, sc), run(b, sc)
    assert rb.controller_info["codegen"] == "c" and rb.controller_info["transcription"]["codegen"] == "c"
    assert len(b.solves) == 300
    assert [s["iterations"] for s in a.solves] == [s["iterations"] for s in b.solves]
    np.testing.assert_array_equal(ra.u_cmd, rb.u_cmd)
    assert ra.cost.total == rb.cost.total


def _square_sin() -> ca.Function:
    x = ca.SX.sym("x", 3)
    return ca.Function("graspsim_test_square_sin", [x], [ca.sin(x) * x + ca.exp(-x[0] * x[2])])


def test_library_is_cached_and_loaded_without_compiling(tmp_path, monkeypatch):
    """The first call compiles into the cache; a later process (the in-memory table cleared)
    loads the library without running the compiler, and gets the virtual machine's numbers."""
    monkeypatch.setenv("GRASPSIM_CACHE_DIR", str(tmp_path))
    monkeypatch.setattr(codegen, "_LOADED", {})
    fn = _square_sin()
    first = codegen.compiled(fn)
    libs = list((tmp_path / "casadi").glob("graspsim_test_square_sin-*.so"))
    assert len(libs) == 1 and not list((tmp_path / "casadi").glob("tmp*"))  # no temporary left behind
    monkeypatch.setattr(codegen, "_LOADED", {})

    def no_compiler(*args, **kwargs):
        raise AssertionError("compiled again")

    real_run = codegen.subprocess.run
    monkeypatch.setattr(codegen.subprocess, "run",
                        lambda cmd, **kw: real_run(cmd, **kw) if "--version" in cmd else no_compiler())
    again = codegen.compiled(fn)
    x = np.array([0.3, -1.2, 2.5])
    want = np.array(fn(x)).ravel()
    for f in (first, again):
        np.testing.assert_array_equal(np.array(f(x)).ravel(), want)


def test_without_a_compiler_the_error_names_it(monkeypatch):
    """``codegen="c"`` with no C compiler, or one that fails, is a ConfigError naming the
    option and the compiler; an unknown codegen is refused with the allowed values."""
    sc = Scenario(reference_spec=SHORT, conventions=COARSE)
    monkeypatch.setattr(rti, "_SOLVERS", {})  # no solver of an earlier test, already compiled
    monkeypatch.setenv("CC", "graspsim-no-such-cc")
    with pytest.raises(ConfigError, match="codegen.*graspsim-no-such-cc"):
        make("mpc_rti", prediction_horizon=0.1, codegen="c").reset(sc)
    monkeypatch.setenv("CC", "false")  # a "compiler" that fails
    monkeypatch.setattr(codegen, "_LOADED", {})
    with pytest.raises(ConfigError, match="codegen.*failed on the generated"):
        y = ca.SX.sym("y")
        codegen.compiled(ca.Function("graspsim_test_other", [y], [y * y + 1]))
    with pytest.raises(ConfigError, match="codegen.*llvm.*one of off, c"):
        make("mpc_rti", codegen="llvm")
    with pytest.raises(ConfigError, match="codegen.*llvm.*one of off, c"):
        TranscriptionOptions(codegen="llvm")


def test_a_failed_compile_leaves_no_library_and_names_the_function(tmp_path, monkeypatch):
    """Two functions compiled side by side, one of which the compiler refuses: the error names it,
    the other is whole in the cache, and nothing half-written is left."""
    monkeypatch.setenv("GRASPSIM_CACHE_DIR", str(tmp_path))
    monkeypatch.setattr(codegen, "_LOADED", {})
    y = ca.SX.sym("y")
    good = ca.Function("graspsim_test_good", [y], [y * 3])
    bad = ca.Function("graspsim_test_bad", [y], [y * 5])
    real = codegen.subprocess.Popen

    def popen(cmd, **kw):  # the compiler fails on the bad function's source only
        return real(["false"] if any("graspsim_test_bad" in c for c in cmd) else cmd, **kw)

    monkeypatch.setattr(codegen.subprocess, "Popen", popen)
    with pytest.raises(ConfigError, match="codegen.*failed on the generated graspsim_test_bad.c"):
        codegen.compiled_all([good, bad])
    left = sorted(p.name.split("-")[0] for p in (tmp_path / "casadi").iterdir())
    assert left == [".lock", "graspsim_test_good"]  # the lock file, the good library whole, no temporary


def test_the_process_default_and_auto(monkeypatch):
    """MPC's ``codegen=None`` takes ``$GRASPSIM_CODEGEN`` (unset: off); ``auto`` is ``c`` with a
    compiler and ``off`` without; a bad value of the variable is a ConfigError naming it."""
    monkeypatch.delenv(codegen.ENV, raising=False)
    assert make("mpc").codegen == "off"
    monkeypatch.setenv(codegen.ENV, "c")
    assert make("mpc").codegen == "c" and make("mpc", codegen="off").codegen == "off"
    monkeypatch.setenv(codegen.ENV, "auto")
    assert make("mpc_rti").codegen == "c"
    monkeypatch.setenv("CC", "graspsim-no-such-cc")
    assert make("mpc").codegen == "off" and codegen.resolve("auto") == "off"
    monkeypatch.setenv(codegen.ENV, "fast")
    with pytest.raises(ConfigError, match="GRASPSIM_CODEGEN.*fast.*one of off, c, auto"):
        make("mpc")


def test_sweeps_set_the_default_for_their_runs_and_restore_it(monkeypatch):
    """``--codegen``: auto by default for the sweeps over noise at one tissue (one MPC structure),
    off for ``mismatch`` (a structure per cell); the sweep's setting holds within it and the
    variable is as it was afterwards (so a command run in-process leaves no trace)."""
    from graspsim.cli import build_parser
    from graspsim.commands.sweeping import codegen_setting

    parser = build_parser()
    assert {c: parser.parse_args([c]).codegen for c in ("map", "reproduce", "mpc-study", "mismatch")} == {
        "map": "auto", "reproduce": "auto", "mpc-study": "auto", "mismatch": "off"}
    monkeypatch.delenv(codegen.ENV, raising=False)
    with codegen_setting("c"):
        assert make("mpc").codegen == "c"
    assert codegen.ENV not in os.environ
    monkeypatch.setenv(codegen.ENV, "off")
    with pytest.raises(RuntimeError), codegen_setting("auto"):
        raise RuntimeError("interrupted")
    assert os.environ[codegen.ENV] == "off"
