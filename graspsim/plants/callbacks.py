"""Safe installation of MuJoCo's process-global passive-force callback.

``mjcb_passive`` is one pointer for the whole process. Plants acquire it here
and release it when closed; it is removed when the last user releases it and
the callback that was there before is put back. Both callbacks act only on
models whose ``userdata`` carries :data:`graspsim.plants.native.TAG`, and take
alpha and beta from that model's own ``userdata``: two grasper models with
different tissue in one process do not clobber each other, and other models
are left alone. The Python and the compiled callback cannot both be installed;
asking for the other one while one is in use is an error.
"""

from __future__ import annotations

import threading

import mujoco

from graspsim.errors import ConfigError, GraspsimError
from graspsim.plants.native import TAG, native_passive_callback
from graspsim.tissue import tissue_force

CALLBACKS = ("native", "python")

_lock = threading.Lock()
_state = {"kind": None, "users": 0, "previous": None}


def python_passive_callback(model, data) -> None:
    """The tissue force of Eq. 1 added to ``qfrc_passive`` of a tagged grasper (Python, takes the GIL)."""
    ud = data.userdata
    if ud.shape[0] >= 3 and ud[0] == TAG:
        data.qfrc_passive[0] -= tissue_force(data.qpos[0], ud[1], ud[2])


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
            _state["previous"] = mujoco.get_mjcb_passive()
            if kind == "python":
                mujoco.set_mjcb_passive(python_passive_callback)
            else:
                mujoco.set_mjcb_passive(native_passive_callback().ctypes)
            _state["kind"] = kind
        _state["users"] += 1


def release() -> None:
    """One user fewer; the last one restores the callback that was there before."""
    with _lock:
        if not _state["users"]:
            return
        _state["users"] -= 1
        if not _state["users"]:
            mujoco.set_mjcb_passive(_state["previous"])
            _state["kind"] = None
            _state["previous"] = None


def installed() -> str | None:
    """Which callback graspsim has installed now, or None."""
    return _state["kind"]
