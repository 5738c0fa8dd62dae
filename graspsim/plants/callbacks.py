"""Safe installation of MuJoCo's process-global passive-force callback.

``mjcb_passive`` is one pointer for the whole process. Plants acquire it here
and release it when closed; it is removed when the last user releases it and
the callback that was there before is put back. Both callbacks act only on
models whose ``userdata`` carries :data:`graspsim.plants.native.TAG`, and take
alpha and beta (or, on a tissue model of :mod:`graspsim.tissues`, its callbacks and
parameters) from that model's own ``userdata``; ``mjcb_act_dyn`` (the tissue's internal
states as activations of a carrier actuator) is installed and restored with it: two grasper models with
different tissue in one process do not clobber each other, and other models
are left alone. The Python and the compiled callback cannot both be installed;
asking for the other one while one is in use is an error.
"""

from __future__ import annotations

import threading

import mujoco
import numpy as np

from graspsim.errors import ConfigError, GraspsimError
from graspsim.plants.native import HEADER_N, TAG, TAG_N, native_act_dyn_callback, native_passive_callback
from graspsim.tissues.exponential import tissue_force

CALLBACKS = ("native", "python")

_lock = threading.Lock()
_state = {"kind": None, "users": 0, "previous": None}


_PY_TISSUES: dict[int, object] = {}
"""Python-callback tissue laws by key (userdata[1] of a TAG_N jaw under the python callback)."""


def python_tissue_key(tissue) -> int:
    """The key under which the python callbacks find ``tissue``'s model (userdata[1])."""
    from graspsim.tissues import model_of

    law = model_of(tissue)
    for key, known in _PY_TISSUES.items():
        if known is law:
            return key
    key = len(_PY_TISSUES) + 1
    _PY_TISSUES[key] = law
    return key


def _python_tissue(data):
    ud = data.userdata
    law = _PY_TISSUES[int(ud[1])]
    adr, nprm = int(ud[4]), int(ud[5])
    prm = np.array(ud[HEADER_N : HEADER_N + nprm])
    return law, prm, adr


def python_passive_callback(model, data) -> None:
    """The tissue force of Eq. 1 (or of a tissue model) added to ``qfrc_passive`` of a tagged grasper
    (Python, takes the GIL)."""
    ud = data.userdata
    if ud.shape[0] >= 3 and ud[0] == TAG:
        data.qfrc_passive[0] -= tissue_force(data.qpos[0], ud[1], ud[2])
    elif ud.shape[0] >= HEADER_N and ud[0] == TAG_N:
        law, prm, adr = _python_tissue(data)
        n = model.actuator_actnum[int(ud[3])] if ud[3] >= 0 else 0
        z = data.act[adr : adr + n]
        data.qfrc_passive[0] -= law.force(data.qpos[0], data.qvel[0], z, prm)


def python_act_dyn_callback(model, data, i) -> float:
    """z' of a tagged grasper's tissue states into ``act_dot`` of its carrier (Python)."""
    ud = data.userdata
    if ud.shape[0] < HEADER_N or ud[0] != TAG_N or i != int(ud[3]):
        return 0.0
    law, prm, adr = _python_tissue(data)
    n = int(model.actuator_actnum[i])
    p, v, z = data.qpos[0], data.qvel[0], data.act[adr : adr + n]
    rates = [law.internal_rate(j, p, v, z, prm) for j in range(n)]
    data.act_dot[adr : adr + n] = rates
    return float(rates[-1])


def acquire(kind: str) -> None:
    """Install the ``kind`` callback (or count one more user of it)."""
    if kind not in CALLBACKS:
        raise ConfigError("tissue_callback", kind, "allowed: one of " + ", ".join(CALLBACKS))
    with _lock:
        if _state["users"] and _state["kind"] != kind:
            raise GraspsimError(
                f"tissue_callback: the {_state['kind']} callback is in use by another plant in "
                f"this process; close it before using the {kind} one"
            )
        if not _state["users"]:
            _state["previous"] = (mujoco.get_mjcb_passive(), mujoco.get_mjcb_act_dyn())
            if kind == "python":
                mujoco.set_mjcb_passive(python_passive_callback)
                mujoco.set_mjcb_act_dyn(python_act_dyn_callback)
            else:
                mujoco.set_mjcb_passive(native_passive_callback().ctypes)
                mujoco.set_mjcb_act_dyn(native_act_dyn_callback().ctypes)
            _state["kind"] = kind
        _state["users"] += 1


def release() -> None:
    """One user fewer; the last one restores the callback that was there before."""
    with _lock:
        if not _state["users"]:
            return
        _state["users"] -= 1
        if not _state["users"]:
            mujoco.set_mjcb_passive(_state["previous"][0])
            mujoco.set_mjcb_act_dyn(_state["previous"][1])
            _state["kind"] = None
            _state["previous"] = None


def installed() -> str | None:
    """Which callback graspsim has installed now, or None."""
    return _state["kind"]
