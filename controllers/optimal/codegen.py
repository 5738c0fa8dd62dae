"""CasADi functions as compiled C: the generated source built once by the system C compiler, then cached.

CasADi evaluates an SX ``Function`` in its virtual machine, one instruction at a time. The RTI's
preparation (:mod:`graspsim.controllers.optimal.rti`) is ~90,000 such instructions per re-plan on
MPC's problem (K = 100, Radau 3), most of the step's time. Generated as C
(:class:`casadi.CodeGenerator`) and compiled, the same instructions run as straight-line machine
code, as acados and CasADi's own ``jit`` option run theirs. ``graspsim bench`` times the 1-ms run
with it (``mpc_rti_solve_ms``) and one step both ways on the same problems (``rti_qp_variants``).

**The same numbers.** The generated code is the virtual machine's instruction sequence in the same
order, in IEEE double. It is compiled without ``-ffast-math`` (no reassociation) and with
``-ffp-contract=off``: a fused multiply-add rounds once where the virtual machine rounds twice, and
compilers fuse by default where the processor has the instruction. So the compiled function's
outputs equal the virtual machine's to the bit (``tests/test_codegen.py``).

**The cache.** The library is ``<cache root>/casadi/<name>-<key>.so``, the cache root of
:func:`graspsim.jitcache.cache_root`. The key hashes the generated source, the compiler's version
line, the flags and CasADi's version, so a changed function, compiler or flag is a new file and
nothing is overwritten in place. Each library is compiled under a temporary name in the same
directory and renamed into place: two processes starting at once at most compile it twice, and
neither loads a half-written file. A library found is loaded without compiling. If the cache
cannot be written, the library goes to a temporary directory of the process.

**The compiler** is ``$CC``, else ``cc``. Without one, :func:`compiled` raises a
:class:`~graspsim.errors.ConfigError` that names it. Compiling MPC's preparation at ``-O1`` took
33-49 s here (2-core EPYC virtual machine, gcc 12), once per problem structure and machine.
"""

from __future__ import annotations

import hashlib
import os
import shutil
import subprocess
import tempfile
from functools import lru_cache
from pathlib import Path

import casadi as ca

from graspsim.errors import ConfigError
from graspsim.jitcache import cache_root

FLAGS = ("-O1", "-fPIC", "-shared", "-ffp-contract=off")
"""The compiler's flags: -O1, position-independent shared code, no fused multiply-add. On the RTI's
preparation (measured here, gcc 12): -O1 compiled in 33 s and its call took 0.054 ms, -O3 in
59 s and 0.045 ms, -O0 in 7 s and 0.15 ms (the virtual machine: 0.55 ms)."""
CODEGEN = ("off", "c")
"""``"off"``: CasADi's virtual machine; ``"c"``: generated C, compiled (this module)."""

_LOADED: dict[Path, ca.Function] = {}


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


def compiled(fn: ca.Function, *, option: str = "rti_codegen") -> ca.Function:
    """``fn`` as a function of the compiled library of its generated C, compiled on first use.

    Args:
        fn: a CasADi Function (SX, or anything CasADi generates code for).
        option: the option that asked for compiled code, named in the errors.

    Raises:
        ConfigError: there is no C compiler, or it failed on the generated source (its message
            is in the error).
    """
    cc = compiler()
    if cc is None:
        raise ConfigError(option, "c", f"allowed: 'off' on a machine without a C compiler "
                                       f"({os.environ.get('CC') or 'cc'!r} is not on the PATH; set CC to one)")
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
    if path in _LOADED:
        return _LOADED[path]
    if not path.exists():
        with tempfile.TemporaryDirectory(dir=path.parent) as tmp:
            src = Path(tmp) / f"{name}.c"
            src.write_text(source)
            lib = Path(tmp) / path.name
            out = subprocess.run([cc, *FLAGS, str(src), "-o", str(lib)], capture_output=True, text=True,
                                 check=False)
            if out.returncode != 0:
                tail = (out.stderr or out.stdout).strip().splitlines()[-3:]
                raise ConfigError(option, "c", f"allowed: 'off' ({cc} failed on the generated {name}.c: "
                                               + " / ".join(tail) + ")")
            os.replace(lib, path)  # atomic: another process sees the whole file or none
    _LOADED[path] = fn_c = ca.external(name, str(path))
    return fn_c
