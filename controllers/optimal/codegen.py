"""CasADi functions as compiled C: the generated source built once by the system C compiler, then cached.

CasADi evaluates an SX ``Function`` in its virtual machine, one instruction at a time. MPC's
re-plans are mostly such evaluations: the NLP solver's objective, constraints and their
derivatives (~75,000 instructions per iteration of fatrop on MPC's problem, K = 100, Radau 3, and
~50,000 once per solve), and the RTI's preparation (~90,000 per step,
:mod:`graspsim.controllers.optimal.rti`). Generated as C (:class:`casadi.CodeGenerator`) and
compiled, the same instructions run as straight-line machine code, as acados and CasADi's own
``jit`` option run theirs. ``graspsim bench`` times MPC's solves both ways (``mpc_solve_ms``,
``mpc_solve_ms_vm``), the 1-ms RTI run with it (``mpc_rti_solve_ms``) and one RTI step both ways on
the same problems (``rti_qp_variants``).

**The same numbers.** The generated code is the virtual machine's instruction sequence in the same
order, in IEEE double. It is compiled without ``-ffast-math`` (no reassociation) and with
``-ffp-contract=off``: a fused multiply-add rounds once where the virtual machine rounds twice, and
compilers fuse by default where the processor has the instruction. So the compiled function's
outputs equal the virtual machine's to the bit (``tests/test_codegen.py``), and so do a solver's
iterates and a closed loop's forces.

**The cache.** The library is ``<cache root>/casadi/<name>-<key>.so``, the cache root of
:func:`graspsim.jitcache.cache_root`. The key hashes the generated source, the compiler's version
line, the flags and CasADi's version, so a changed function, compiler or flag is a new file and
nothing is overwritten in place. The libraries a call needs are compiled side by side, each under
a temporary name in the same directory, renamed into place once whole, under a lock on the
directory: processes starting at once compile a library once, and none loads a half-written file.
A library found is loaded without compiling. If the cache cannot be written, the library goes to a
temporary directory of the process.

**The compiler** is ``$CC``, else ``cc``. Without one, :func:`compiled` raises a
:class:`~graspsim.errors.ConfigError` that names it. Measured here (2-core EPYC virtual machine,
gcc 12, ``-O1``): MPC's NLP functions compile in ~20-30 s side by side, the RTI's preparation in
33-49 s, once per problem structure and machine.

**Who asks.** A controller's ``codegen`` option (MPC's), resolved by :func:`resolve`: ``"off"``,
``"c"``, ``"auto"`` (``"c"`` where there is a compiler), or None for the process's default,
:data:`ENV`, which the sweep commands set from their ``--codegen``.
"""

from __future__ import annotations

import hashlib
import os
import shutil
import subprocess
import tempfile
from contextlib import contextmanager
from functools import lru_cache
from pathlib import Path

import casadi as ca

from graspsim.errors import ConfigError, require_choice
from graspsim.jitcache import cache_root

FLAGS = ("-O1", "-fPIC", "-shared", "-ffp-contract=off")
"""The compiler's flags: -O1, position-independent shared code, no fused multiply-add. On the RTI's
preparation (measured here, gcc 12): -O1 compiled in 33 s and its call took 0.054 ms, -O3 in
59 s and 0.045 ms, -O0 in 7 s and 0.15 ms (the virtual machine: 0.55 ms)."""
CODEGEN = ("off", "c")
"""``"off"``: CasADi's virtual machine; ``"c"``: generated C, compiled (this module)."""
SETTINGS = (*CODEGEN, "auto")
"""What a controller's ``codegen`` option or :data:`ENV` may say: one of :data:`CODEGEN`, or
``"auto"``: ``"c"`` where there is a C compiler, else ``"off"``."""
ENV = "GRASPSIM_CODEGEN"
"""The process's default where a controller's ``codegen`` is None (unset: ``"off"``). The sweep
commands set it from their ``--codegen`` for themselves and their workers."""

_LOADED: dict[Path, ca.Function] = {}


def resolve(value: str | None, *, option: str = "codegen") -> str:
    """``"off"`` or ``"c"`` for a ``codegen`` setting: None takes :data:`ENV` (unset or empty: ``"off"``),
    ``"auto"`` is ``"c"`` where :func:`compiler` finds one. A value outside :data:`SETTINGS` is a
    ConfigError naming ``option`` (or the variable)."""
    if value is None:
        value = os.environ.get(ENV) or "off"
        option = ENV
    require_choice(option, value, SETTINGS)
    if value == "auto":
        return "c" if compiler() else "off"
    return value


def compiler() -> str | None:
    """The C compiler's path: ``$CC``, else ``cc``, on the PATH; None if there is none."""
    return shutil.which(os.environ.get("CC") or "cc")


@lru_cache(maxsize=4)
def _compiler_version(cc: str) -> str:
    out = subprocess.run([cc, "--version"], capture_output=True, text=True, check=False)
    return (out.stdout or out.stderr).splitlines()[0] if (out.stdout or out.stderr) else cc


def library_path(fn: ca.Function, source: str, cc: str) -> Path:
    """Where the compiled ``fn`` of generated ``source`` lives in the cache (see the module docstring)."""
    key = hashlib.sha256("\n".join([source, _compiler_version(cc), " ".join(FLAGS),
                                    ca.__version__]).encode()).hexdigest()[:16]
    return cache_root() / "casadi" / f"{fn.name()}-{key}.so"


@lru_cache(maxsize=1)
def _scratch() -> str:
    return tempfile.mkdtemp(prefix="graspsim-casadi-")


def compiled(fn: ca.Function, *, option: str = "codegen") -> ca.Function:
    """``fn`` as a function of the compiled library of its generated C, compiled on first use.

    Args:
        fn: a CasADi Function (SX, or anything CasADi generates code for).
        option: the option that asked for compiled code, named in the errors.

    Raises:
        ConfigError: there is no C compiler, or it failed on the generated source (its message
            is in the error).
    """
    return compiled_all([fn], option=option)[0]


def compiled_all(fns: list[ca.Function], *, option: str = "codegen") -> list[ca.Function]:
    """Each of ``fns`` as :func:`compiled` gives it; the libraries not yet in the cache are compiled
    side by side, one compiler process each (an NLP solver's five or six functions compile in about
    the time of the largest). Raises as :func:`compiled`; nothing is left in the cache but whole
    libraries."""
    cc = compiler()
    if cc is None:
        raise ConfigError(option, "c", f"allowed: 'off' on a machine without a C compiler "
                                       f"({os.environ.get('CC') or 'cc'!r} is not on the PATH; set CC to one)")
    paths, todo = [], {}
    for fn in fns:
        name = fn.name()
        cg = ca.CodeGenerator(f"{name}.c", {"with_header": False})
        cg.add(fn)
        source = cg.dump()
        path = library_path(fn, source, cc)
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            writable = os.access(path.parent, os.W_OK)
        except OSError:
            writable = False
        if not writable and not path.exists():  # the cache cannot be written: this process's own directory
            path = Path(_scratch()) / path.name
        paths.append((name, path))
        if path not in _LOADED and not path.exists():
            todo[path] = (name, source)
    if todo:
        with _lock(next(iter(todo)).parent):  # one process compiles; the others then find its libraries
            todo = {p: v for p, v in todo.items() if not p.exists()}
            if todo:
                _build(cc, todo, option)
    out = []
    for name, path in paths:
        if path not in _LOADED:
            _LOADED[path] = ca.external(name, str(path))
        out.append(_LOADED[path])
    return out


@contextmanager
def _lock(directory: Path):
    """An exclusive lock on ``directory``'s ``.lock`` file (``fcntl.flock``, held until the block ends;
    none where there is no ``fcntl``): processes that start at once compile a library once."""
    try:
        import fcntl
    except ImportError:  # not POSIX: at most a library compiled twice, each renamed whole into place
        yield
        return
    with open(directory / ".lock", "a") as fh:
        fcntl.flock(fh, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(fh, fcntl.LOCK_UN)


def _build(cc: str, todo: dict[Path, tuple[str, str]], option: str) -> None:
    """Compile each (name, source) into its path: one compiler process each, all at once, each under a
    temporary name in the cache's directory, renamed into place once whole (atomic: another process
    sees the whole file or none)."""
    with tempfile.TemporaryDirectory(dir=next(iter(todo)).parent) as tmp:
        procs = []
        for path, (name, source) in todo.items():
            src = Path(tmp) / f"{name}.c"
            src.write_text(source)
            lib = Path(tmp) / path.name
            procs.append((path, name, lib, subprocess.Popen([cc, *FLAGS, str(src), "-o", str(lib)],
                                                           stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                                                           text=True)))
        failed = None
        try:
            for path, name, lib, proc in procs:
                log, _ = proc.communicate()
                if proc.returncode != 0 and failed is None:
                    tail = log.strip().splitlines()[-3:]
                    failed = f"allowed: 'off' ({cc} failed on the generated {name}.c: " + " / ".join(tail) + ")"
                elif proc.returncode == 0:
                    os.replace(lib, path)
        finally:  # interrupted: no compiler outlives the call (its temporary directory goes with it)
            for *_, proc in procs:
                if proc.poll() is None:
                    proc.kill()
                    proc.wait()
        if failed is not None:
            raise ConfigError(option, "c", failed)
