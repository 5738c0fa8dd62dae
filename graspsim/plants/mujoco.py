"""The MuJoCo plant: ``mjcf/grasper.xml`` with the tissue force added at every RK4 stage.

The MJCF gives the structure (a slide joint, an explicit inertial, a
force-limited motor); graspsim writes mass, damping, actuator limit, timestep,
the RK4 integrator and zero gravity from its validated parameters through
dm_control's ``mjcf`` module, so that one set of parameters drives both
backends. The exponential tissue force is added by a passive-force callback
(:mod:`graspsim.plants.callbacks`): ``qfrc_applied`` would be held through the
RK4 stages, which is wrong for a stiff spring; the callback is evaluated at
every stage and matches the RK4 ODE to round-off.

Another tissue model of :mod:`graspsim.tissues` (``Scenario.plant_tissue``) has its force
added by its own compiled callback, and its internal states z_1..z_n ride as the
activations of a carrier actuator (``tissue_state``: ``dyntype="user"``, ``actdim=n``,
gain 0) whose rates ``mjcb_act_dyn`` writes, so MuJoCo's own RK4 integrates (p, v, z)
together; the plant's state is (x1, x2, z) (``tests/test_tissue_mujoco.py`` proves the
scheme, ``tests/test_plant_tissue.py`` the closed loop).
"""

from __future__ import annotations

import os
from importlib import resources
from pathlib import Path

import mujoco
import numpy as np

from graspsim.errors import ConfigError
from graspsim.plants import callbacks
from graspsim.plants.base import PlantBackend
from graspsim.plants.native import HEADER_N, TAG, TAG_N, mj_step_address, tissue_callbacks

CARRIER = "tissue_state"
"""Name of the actuator whose activations are the tissue's internal states z (gain 0)."""

def default_mjcf() -> Path:
    """The grasper model shipped with graspsim (package data of ``graspsim.mjcf``)."""
    return Path(str(resources.files("graspsim.mjcf").joinpath("grasper.xml")))


def grasper_xml(scenario, mjcf_path: str | Path | None = None) -> str:
    """The grasper MJCF for ``scenario`` (its tissue, actuator limit and physics step), as a string."""
    # dm_control picks an OpenGL backend at import; the jaw needs none (headless rollouts).
    os.environ.setdefault("MUJOCO_GL", "disable")
    from dm_control import mjcf

    path = Path(mjcf_path) if mjcf_path is not None else default_mjcf()
    if not path.is_file():
        raise ConfigError("mjcf", str(path), "allowed: the path of an existing MJCF file")
    try:
        root = mjcf.from_path(str(path))
    except Exception as exc:  # dm_control raises several types for a bad file
        raise ConfigError("mjcf", str(path), f"allowed: a valid MJCF file ({_first_line(exc)})") from None
    tissue, conv = scenario.tissue, scenario.conventions
    joints = root.find_all("joint")
    motors = root.find_all("actuator")
    slides = [j for j in joints if j.type == "slide"]
    if len(joints) != 1 or len(slides) != 1 or len(motors) != 1:
        raise ConfigError(
            "mjcf", str(path), "allowed: a model with exactly one slide joint and one actuator on it"
        )
    joint, motor = slides[0], motors[0]
    body = joint.parent
    if body.inertial is None:
        raise ConfigError("mjcf", str(path), "allowed: a jaw body with an explicit <inertial>")
    body.inertial.mass = tissue.mass
    joint.damping = tissue.damping
    joint.armature = 0.0
    motor.forcelimited = "true"
    motor.forcerange = [-tissue.peak_force, tissue.peak_force]
    root.option.timestep = conv.step
    root.option.integrator = "RK4"
    root.option.gravity = [0.0, 0.0, 0.0]
    record = getattr(scenario, "plant_tissue", None)
    if record is None:
        root.size.nuserdata = max(3, root.size.nuserdata or 0)
    else:
        root.size.nuserdata = max(HEADER_N + len(record.packed()), root.size.nuserdata or 0)
        if record.n_internal:
            # the tissue's internal states ride as this actuator's activations: user dynamics
            # (mjcb_act_dyn), integrated by MuJoCo's RK4 with the jaw; gain 0, so no force
            root.actuator.add("general", name=CARRIER, joint=joint, dyntype="user",
                              actdim=record.n_internal, gainprm=[0.0], biastype="none")
    return root.to_xml_string()


def load_model(scenario, mjcf_path: str | Path | None = None) -> mujoco.MjModel:
    """Compile the grasper for ``scenario``: its tissue, its actuator limit, its physics step."""
    xml = grasper_xml(scenario, mjcf_path)
    try:
        return mujoco.MjModel.from_xml_string(xml)
    except ValueError as exc:
        raise ConfigError("mjcf", str(mjcf_path or default_mjcf()),
                          f"allowed: a model MuJoCo compiles ({_first_line(exc)})") from None


def _first_line(exc: Exception) -> str:
    return str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__


class MujocoPlant(PlantBackend):
    """The jaw in MuJoCo; ``tissue_callback`` is ``"native"`` (compiled) or ``"python"``."""

    name = "mujoco"

    def __init__(self, scenario, *, mjcf_path=None, tissue_callback: str = "native") -> None:
        if tissue_callback not in callbacks.CALLBACKS:
            raise ConfigError(
                "tissue_callback", tissue_callback, "allowed: one of " + ", ".join(callbacks.CALLBACKS)
            )
        self.model = load_model(scenario, mjcf_path)
        self.data = mujoco.MjData(self.model)
        record = scenario.plant_tissue
        self.n_internal = 0 if record is None else record.n_internal
        self._adr = 0
        if record is None:  # the paper's exponential: alpha and beta
            self._userdata = (TAG, scenario.tissue.alpha, scenario.tissue.beta)
        else:
            carrier = -1
            if self.n_internal:
                carrier = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_ACTUATOR, CARRIER)
                self._adr = int(self.model.actuator_actadr[carrier])
            if tissue_callback == "native":
                passive, act_dyn = tissue_callbacks(record)
                fns = (float(passive.address), float(act_dyn.address))
            else:
                fns = (float(callbacks.python_tissue_key(record)), 0.0)
            prm = record.packed()
            self._userdata = (TAG_N, *fns, float(carrier), float(self._adr), float(len(prm)), *prm)
        self.data.userdata[: len(self._userdata)] = self._userdata
        self.substeps = scenario.conventions.substeps
        self.tissue_callback = tissue_callback
        callbacks.acquire(tissue_callback)
        self._open = True
        self._x = np.zeros(2 + self.n_internal)

    def reset(self, x0=(0.0, 0.0)) -> None:
        mujoco.mj_resetData(self.model, self.data)
        self.data.userdata[: len(self._userdata)] = self._userdata
        self.data.qpos[0], self.data.qvel[0] = float(x0[0]), float(x0[1])
        x = np.zeros(2 + self.n_internal)
        x[: len(x0)] = x0
        self.data.act[self._adr : self._adr + self.n_internal] = x[2:]
        self._x[:] = x

    def step(self, force: float) -> float:
        d = self.data
        d.ctrl[0] = force
        for _ in range(self.substeps):
            mujoco.mj_step(self.model, d)
        return float(d.actuator_force[0])

    @property
    def state(self) -> np.ndarray:
        d, a = self.data, self._adr
        return np.concatenate([[d.qpos[0], d.qvel[0]], d.act[a : a + self.n_internal]])

    def compiled_step(self):
        d = self.data
        plant = (mj_step_address(), self.model._address, d._address, d.ctrl, d.qpos, d.qvel,
                 d.actuator_force, self.substeps, d.act, self._adr)
        self._x[:] = self.state
        return "mujoco", plant, self._x

    def close(self) -> None:
        if getattr(self, "_open", False):
            self._open = False
            callbacks.release()

    def __del__(self) -> None:
        self.close()
