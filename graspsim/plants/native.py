"""MuJoCo without Python in the inner loop: a compiled tissue-force callback and a compiled step.

* :func:`native_passive_callback` is the tissue force of :mod:`graspsim.tissues.exponential`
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
from graspsim.tissues.exponential import tissue_force

TAG = 7324.081924454064
"""userdata[0] of a graspsim jaw on the exponential tissue: userdata = (TAG, alpha, beta)."""

TAG_N = 7324.081924454065
"""userdata[0] of a graspsim jaw on a tissue model of :mod:`graspsim.tissues`: userdata =
(TAG_N, passive, act_dyn, carrier, act_adr, n_prm, prm...), where ``passive`` and ``act_dyn``
are the addresses of the model's compiled callbacks (:func:`tissue_callbacks`; exact as
float64: user-space addresses are below 2^53), ``carrier`` the id of the actuator whose
activations are the internal states z, ``act_adr`` their first index in ``d.act`` and
prm the record's packed parameters."""

HEADER_N = 6
"""userdata words before prm on a TAG_N jaw."""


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
_ACT_PROBES = (
    # actuators with activations of two sizes, so that act and act_dot are not empty
    _PROBES[1],
    '<mujoco><size nuserdata="4"/><worldbody><body><joint name="a" type="slide"/>'
    '<inertial pos="0 0 0" mass="1" diaginertia="1 1 1"/></body></worldbody>'
    '<actuator><general joint="a" dyntype="user" actdim="3" gainprm="0"/></actuator></mujoco>',
)
_ACT_FIELDS = ("act", "act_dot")
_SCAN_WORDS = 1 << 15
"""Words of mjData scanned at most (256 KB; the struct is 162 KB in MuJoCo 4.0)."""


def _candidates(xml: str, names=_FIELDS) -> dict[str, set[int]]:
    model = mujoco.MjModel.from_xml_string(xml)
    data = mujoco.MjData(model)
    wanted = {name: getattr(data, name).ctypes.data for name in (*_FIELDS, *names)}
    words = (ctypes.c_uint64 * _SCAN_WORDS).from_address(data._address)
    hits: dict[str, set[int]] = {name: set() for name in wanted}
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
    out = {k: min(v) for k, v in found.items()}
    act: dict[str, set[int]] | None = None
    for xml in _ACT_PROBES:
        hits = _candidates(xml, _ACT_FIELDS)
        act = hits if act is None else {k: act[k] & hits[k] for k in _ACT_FIELDS}
    assert act is not None
    if not all(len(act[k]) == 1 for k in _ACT_FIELDS):
        raise GraspsimError(
            f"could not locate mjData's act/act_dot fields in this MuJoCo {mujoco.__version__} "
            f"(candidates {act}); use --tissue-callback python"
        )
    out.update({k: min(act[k]) for k in _ACT_FIELDS})
    return out


@functools.lru_cache(maxsize=1)
def native_passive_callback():
    """The compiled tissue-force callback (a numba ``cfunc``); ``.address`` is its C pointer."""
    off = mjdata_offsets()
    oq, of, ou = off["qpos"], off["qfrc_passive"], off["userdata"]
    nw = max(oq, of, ou) + 1
    tag = TAG

    tag_n = TAG_N

    @cfunc(types.void(types.voidptr, types.voidptr), nopython=True)
    def passive(m, d):
        words = carray(_i64_ptr_from_void(d), (nw,))
        if words[ou] == 0:
            return
        ud = carray(_f64_ptr(words[ou]), (3,))
        if ud[0] == tag_n:  # a tissue model: its own compiled callback (tissue_callbacks)
            _call_void2(int(ud[1]), m, d)
            return
        if ud[0] != tag:
            return
        qpos = carray(_f64_ptr(words[oq]), (1,))
        qfrc = carray(_f64_ptr(words[of]), (1,))
        qfrc[0] -= tissue_force(qpos[0], ud[1], ud[2])

    return passive


@functools.lru_cache(maxsize=1)
def native_act_dyn_callback():
    """The compiled ``mjcb_act_dyn``: on a TAG_N jaw's carrier, the model's z' (else 0)."""
    off = mjdata_offsets()
    ou = off["userdata"]
    nw = ou + 1
    tag_n = TAG_N

    @cfunc(types.float64(types.voidptr, types.voidptr, types.int32), nopython=True)
    def act_dyn(m, d, i):
        words = carray(_i64_ptr_from_void(d), (nw,))
        if words[ou] == 0:
            return 0.0
        ud = carray(_f64_ptr(words[ou]), (4,))
        if ud[0] != tag_n or i != int(ud[3]):
            return 0.0
        return _call_f64_3(int(ud[2]), m, d, i)

    return act_dyn


_TISSUE_CALLBACKS: dict = {}


def tissue_callbacks(tissue):
    """``(passive, act_dyn)`` numba ``cfunc`` of ``tissue``'s model, one pair per model and n.

    ``passive(m, d)`` subtracts the model's force F(p, v, z) from ``qfrc_passive[0]``;
    ``act_dyn(m, d, i)`` writes z_j' into ``act_dot`` of the carrier (MuJoCo lets a
    multi-dimensional user activation do so) and returns the last one (which MuJoCo stores
    itself when n == 1). z is read from ``d.act`` of the RK4 stage, so MuJoCo's RK4 integrates
    (p, v, z) together. Both read prm from userdata (layout: :data:`TAG_N`).
    """
    from numba.np.unsafe.ndarray import to_fixed_tuple

    from graspsim.tissues import model_of
    from graspsim.tissues.base import jaw_acceleration  # noqa: F401  (the jaw is MuJoCo's)

    model = model_of(tissue)
    n = tissue.n_internal
    key = (model.name, model.force, model.internal_rate, n)
    if key in _TISSUE_CALLBACKS:
        return _TISSUE_CALLBACKS[key]
    off = mjdata_offsets()
    oq, ov, of, ou, oa, od = (off[k] for k in ("qpos", "qvel", "qfrc_passive", "userdata", "act", "act_dot"))
    nw = max(off.values()) + 1
    head = HEADER_N
    force_fn, rate_fn = model.force, model.internal_rate

    if n == 0:

        @register_jitable(inline="always")
        def states(words, adr):
            return ()

    else:

        @register_jitable(inline="always")
        def states(words, adr):
            act = carray(_f64_ptr(words[oa]), (adr + n,))
            return to_fixed_tuple(act[adr:], n)

    @register_jitable(inline="always")
    def params(words):
        hd = carray(_f64_ptr(words[ou]), (head,))
        full = carray(_f64_ptr(words[ou]), (head + int(hd[5]),))
        return int(hd[4]), full[head:]

    @cfunc(types.void(types.voidptr, types.voidptr), nopython=True)
    def passive(m, d):
        words = carray(_i64_ptr_from_void(d), (nw,))
        adr, prm = params(words)
        qpos = carray(_f64_ptr(words[oq]), (1,))
        qvel = carray(_f64_ptr(words[ov]), (1,))
        qfrc = carray(_f64_ptr(words[of]), (1,))
        qfrc[0] -= force_fn(qpos[0], qvel[0], states(words, adr), prm)

    @cfunc(types.float64(types.voidptr, types.voidptr, types.int32), nopython=True)
    def act_dyn(m, d, i):
        words = carray(_i64_ptr_from_void(d), (nw,))
        adr, prm = params(words)
        p = carray(_f64_ptr(words[oq]), (1,))[0]
        v = carray(_f64_ptr(words[ov]), (1,))[0]
        z = states(words, adr)
        out = carray(_f64_ptr(words[od]), (adr + n,))
        last = 0.0
        for j in range(n):
            last = rate_fn(j, p, v, z, prm)
            out[adr + j] = last
        return last

    _TISSUE_CALLBACKS[key] = (passive, act_dyn)
    return passive, act_dyn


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
def _call_void2(typingctx, fn_addr, m, d):
    """Call ``void fn(void*, void*)`` at address ``fn_addr`` (a callback from a callback)."""
    sig = types.void(types.int64, types.voidptr, types.voidptr)

    def codegen(context, builder, signature, args):
        from llvmlite import ir

        fn, mp, dp = args
        vp = context.get_value_type(types.voidptr)
        fnty = ir.FunctionType(ir.VoidType(), [vp, vp])
        builder.call(builder.inttoptr(fn, fnty.as_pointer()), [mp, dp])
        return context.get_dummy_value()

    return sig, codegen


@intrinsic
def _call_f64_3(typingctx, fn_addr, m, d, i):
    """Call ``double fn(void*, void*, int)`` at address ``fn_addr``."""
    sig = types.float64(types.int64, types.voidptr, types.voidptr, types.int32)

    def codegen(context, builder, signature, args):
        from llvmlite import ir

        fn, mp, dp, ip = args
        vp = context.get_value_type(types.voidptr)
        fnty = ir.FunctionType(ir.DoubleType(), [vp, vp, ir.IntType(32)])
        return builder.call(builder.inttoptr(fn, fnty.as_pointer()), [mp, dp, ip])

    return sig, codegen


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
    actuator_force, substeps, act, act_adr)``; the arrays are the bindings' views of
    ``mjData``. ``x`` is (x1, x2, z_1..z_n): the tissue's internal states are the carrier's
    activations ``act[act_adr:act_adr + n]`` (n = 0 on the exponential tissue).
    Returns the applied force, which the actuator's ``forcerange`` has already limited.
    """
    step, m_addr, d_addr, ctrl, qpos, qvel, act_force, n, act, adr = plant
    ctrl[0] = force
    for _ in range(n):
        _call_mj_step(step, m_addr, d_addr)
    x[0] = qpos[0]
    x[1] = qvel[0]
    for j in range(x.shape[0] - 2):
        x[2 + j] = act[adr + j]
    return act_force[0]
