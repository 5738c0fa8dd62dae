"""MuJoCo without Python in the inner loop: a compiled tissue-force callback and a compiled step.

* :func:`native_passive_callback` is the tissue force of :mod:`graspsim.tissue`
  compiled by numba as a C function ``void(const mjModel*, mjData*)``; MuJoCo
  calls it at every RK4 stage like the Python callback, without the GIL.
* :func:`mujoco_sample_step` calls ``mj_step`` of the MuJoCo library by its
  address from compiled code, so :mod:`graspsim.fastloop` runs the whole closed
  loop natively (and caches it on disk: every address is a run-time argument).

The compiled callback reaches ``qpos``, ``qfrc_passive`` and ``userdata`` of
``mjData`` through the struct's pointer fields. Their offsets are found once per
process by scanning a live ``mjData`` for the addresses the bindings report for
those arrays (each must appear exactly where the header puts it: ``qvel``
right after ``qpos``), so no C header or compiler is needed at run time.
"""

from __future__ import annotations

import ctypes
import functools
import glob
import os

import mujoco
from numba import carray, cfunc, types
from numba.extending import intrinsic, register_jitable

from graspsim.errors import GraspsimError
from graspsim.tissue import tissue_force

TAG = 7324.081924454064
"""userdata[0] of a graspsim jaw: the callbacks act only on models that carry it."""


@intrinsic
def _f64_ptr(typingctx, addr):
    """Reinterpret an int64 address as ``double*``."""
    sig = types.CPointer(types.float64)(types.int64)

    def codegen(context, builder, signature, args):
        return builder.inttoptr(args[0], context.get_value_type(types.CPointer(types.float64)))

    return sig, codegen


@intrinsic
def _i64_ptr_from_void(typingctx, ptr):
    """Reinterpret ``void*`` as ``int64*``."""
    sig = types.CPointer(types.int64)(types.voidptr)

    def codegen(context, builder, signature, args):
        return builder.bitcast(args[0], context.get_value_type(types.CPointer(types.int64)))

    return sig, codegen


_PROBES = (
    # a bare jaw, and one whose every other array is non-empty, so that a zero-size
    # array sharing an address with a wanted one cannot be taken for it
    '<mujoco><size nuserdata="3"/><worldbody><body><joint type="slide"/>'
    '<inertial pos="0 0 0" mass="1" diaginertia="1 1 1"/></body></worldbody></mujoco>',
    '<mujoco><size nuserdata="5"/><worldbody><body mocap="true"/><body><joint name="a" type="slide"/>'
    '<joint name="b" type="hinge"/><inertial pos="0 0 0" mass="1" diaginertia="1 1 1"/></body></worldbody>'
    '<actuator><general joint="a" dyntype="filter"/><general joint="b" dyntype="integrator"/>'
    '</actuator></mujoco>',
)
_FIELDS = ("qpos", "qvel", "qfrc_passive", "userdata")
_SCAN_WORDS = 1 << 15
"""Words of mjData scanned at most (256 KB; the struct is 162 KB in MuJoCo 4.0)."""


def _candidates(xml: str) -> dict[str, set[int]]:
    model = mujoco.MjModel.from_xml_string(xml)
    data = mujoco.MjData(model)
    wanted = {name: getattr(data, name).ctypes.data for name in _FIELDS}
    words = (ctypes.c_uint64 * _SCAN_WORDS).from_address(data._address)
    hits: dict[str, set[int]] = {name: set() for name in _FIELDS}
    # Read word by word up to the last wanted field of the header's order and a margin that
    # stays inside the (160 KB) struct; past _SCAN_WORDS the fields were not found (error).
    for i in range(_SCAN_WORDS):
        value = words[i]
        for name, addr in wanted.items():
            if value == addr:
                hits[name].add(i)
        if hits["qfrc_passive"] and all(hits.values()) and i > max(hits["qfrc_passive"]) + 8:
            break
    return hits


@functools.lru_cache(maxsize=1)
def mjdata_offsets() -> dict[str, int]:
    """Word offsets (8 bytes) of the pointer fields of ``mjData`` the compiled callback reads."""
    found: dict[str, set[int]] | None = None
    for xml in _PROBES:
        hits = _candidates(xml)
        found = hits if found is None else {k: found[k] & hits[k] for k in _FIELDS}
    assert found is not None
    # qpos is the first array of mjData's buffer, so the buffer's own pointer matches it too:
    # the field is the one right before qvel, as in mjdata.h.
    found["qpos"] = {i for i in found["qpos"] if i + 1 in found["qvel"]}
    unique = all(len(v) == 1 for v in found.values())
    if not unique:
        raise GraspsimError(
            "could not locate mjData's qpos/qvel/qfrc_passive/userdata fields in this MuJoCo "
            f"{mujoco.__version__} (candidates {found}); use --tissue-callback python"
        )
    return {k: min(v) for k, v in found.items()}


@functools.lru_cache(maxsize=1)
def native_passive_callback():
    """The compiled tissue-force callback (a numba ``cfunc``); ``.address`` is its C pointer."""
    off = mjdata_offsets()
    oq, of, ou = off["qpos"], off["qfrc_passive"], off["userdata"]
    nw = max(oq, of, ou) + 1
    tag = TAG

    @cfunc(types.void(types.voidptr, types.voidptr), nopython=True)
    def passive(m, d):
        words = carray(_i64_ptr_from_void(d), (nw,))
        if words[ou] == 0:
            return
        ud = carray(_f64_ptr(words[ou]), (3,))
        if ud[0] != tag:
            return
        qpos = carray(_f64_ptr(words[oq]), (1,))
        qfrc = carray(_f64_ptr(words[of]), (1,))
        qfrc[0] -= tissue_force(qpos[0], ud[1], ud[2])

    return passive


def _library_path() -> str:
    here = os.path.dirname(mujoco.__file__)
    hits = sorted(glob.glob(os.path.join(here, "libmujoco.so*")) + glob.glob(os.path.join(here, "libmujoco*.dylib")))
    if not hits:
        raise GraspsimError(f"no MuJoCo shared library found beside {mujoco.__file__}")
    return hits[0]


@functools.lru_cache(maxsize=1)
def mj_step_address() -> int:
    """Address of ``mj_step`` in the MuJoCo library the bindings loaded.

    It is passed to the compiled loop as a run-time argument (not baked into the
    machine code), so that loop can be cached on disk like the ODE's.
    """
    lib = ctypes.CDLL(_library_path())
    return ctypes.cast(lib.mj_step, ctypes.c_void_p).value


@intrinsic
def _call_mj_step(typingctx, fn_addr, m_addr, d_addr):
    """Call ``void fn(void*, void*)`` at address ``fn_addr`` with two addresses."""
    sig = types.void(types.int64, types.int64, types.int64)

    def codegen(context, builder, signature, args):
        from llvmlite import ir

        fn, m, d = args
        vp = context.get_value_type(types.voidptr)
        fnty = ir.FunctionType(ir.VoidType(), [vp, vp])
        builder.call(builder.inttoptr(fn, fnty.as_pointer()), [builder.inttoptr(m, vp), builder.inttoptr(d, vp)])
        return context.get_dummy_value()

    return sig, codegen


@register_jitable(inline="always")
def mujoco_sample_step(plant, force, x):
    """Set the motor command, take ``substeps`` mj_step calls, read the state into ``x``.

    ``plant = (mj_step address, model address, data address, ctrl, qpos, qvel,
    actuator_force, substeps)``; the arrays are the bindings' views of ``mjData``.
    Returns the applied force, which the actuator's ``forcerange`` has already limited.
    """
    step, m_addr, d_addr, ctrl, qpos, qvel, act_force, n = plant
    ctrl[0] = force
    for _ in range(n):
        _call_mj_step(step, m_addr, d_addr)
    x[0] = qpos[0]
    x[1] = qvel[0]
    return act_force[0]
