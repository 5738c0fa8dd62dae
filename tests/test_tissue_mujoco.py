"""A tissue's internal states integrated by MuJoCo's own RK4.

The jaw is the grasper of ``mjcf/grasper.xml`` (slide joint, 2 kg, damping 0.5, RK4, no
gravity), written inline. The tissue's internal states z_1..z_n ride as the activation of
a second actuator, ``tissue_state``:

* ``dyntype="user"`` with ``actdim=n``: MuJoCo calls ``mjcb_act_dyn`` for it in
  ``mj_fwdActuation``; with actnum > 1 the callback writes ``act_dot`` itself (MuJoCo
  ``src/engine/engine_forward.c``: "higher-order dynamics, mjcb_act_dyn writes into act_dot
  directly"; for actnum == 1 MuJoCo stores the returned value);
* ``mj_RungeKutta`` puts each stage's state into ``qpos``, ``qvel`` *and* ``act`` before
  ``mj_forwardSkip``, keeps ``act_dot`` of every stage beside ``qacc``, and advances
  ``act`` with the B-weighted sum (``mj_advance`` -> ``mj_nextActivation``: act + h act_dot,
  no clamping unless ``actlimited``). So z is integrated by the same RK4 as the jaw;
* ``gainprm="0"``: the carrier's force is gain * act + bias = 0, so the motor is not
  perturbed. (Putting ``dyntype="user"`` on the motor itself would not do: its force would be
  gain * act_last instead of gain * ctrl; checked below.)

The tissue force on the jaw is added in ``mjcb_passive``, reading z from ``d.act`` of the
stage. Both callbacks are the model's own scalar functions (numpy path). The MuJoCo
trajectory is compared with the numba RK4 of the same n-state ODE
(:func:`graspsim.tissues.dynamics.simulate`) under the same force history.
"""

import mujoco
import numpy as np
import pytest

from graspsim import tissues
from graspsim.tissues import dynamics as D

H = 1e-4  # the paper's physics step [s]


def jaw_xml(n_internal: int, *, motor_dyntype: str = "none") -> str:
    """The grasper jaw with a force motor and, if the tissue has states, their carrier actuator."""
    carrier = (
        f'<general name="tissue_state" joint="squeeze" dyntype="user" actdim="{n_internal}" '
        f'gainprm="0" biastype="none"/>'
        if n_internal
        else ""
    )
    motor = (
        '<motor name="grip" joint="squeeze" gear="1"/>'
        if motor_dyntype == "none"
        else f'<general name="grip" joint="squeeze" dyntype="{motor_dyntype}" gainprm="1"/>'
    )
    return f"""
<mujoco model="tissue-jaw">
  <option timestep="{H}" integrator="RK4" gravity="0 0 0">
    <flag contact="disable" constraint="disable" equality="disable" frictionloss="disable"
          limit="disable" warmstart="disable" filterparent="disable" midphase="disable"
          sensor="disable"/>
  </option>
  <worldbody>
    <body name="jaw">
      <joint name="squeeze" type="slide" axis="1 0 0" damping="0.5" armature="0"/>
      <inertial pos="0 0 0" mass="2" diaginertia="1e-4 1e-4 1e-4"/>
    </body>
  </worldbody>
  <actuator>{motor}{carrier}</actuator>
</mujoco>"""


class TissueCallbacks:
    """mjcb_passive (tissue force on the jaw) and mjcb_act_dyn (z') for one tissue record."""

    def __init__(self, model, tissue):
        self.law = tissues.model_of(tissue)
        self.prm = tissue.packed()
        self.n = tissue.n_internal
        self.carrier = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_ACTUATOR, "tissue_state")
        self.adr = int(model.actuator_actadr[self.carrier]) if self.n else 0
        self.act_dyn_calls = 0

    def passive(self, m, d):
        z = d.act[self.adr : self.adr + self.n]
        d.qfrc_passive[0] -= self.law.force(d.qpos[0], d.qvel[0], z, self.prm)

    def act_dyn(self, m, d, i):
        if i != self.carrier:
            return 0.0
        self.act_dyn_calls += 1
        p, v, z = d.qpos[0], d.qvel[0], d.act[self.adr : self.adr + self.n]
        rates = [self.law.internal_rate(j, p, v, z, self.prm) for j in range(self.n)]
        d.act_dot[self.adr : self.adr + self.n] = rates
        return rates[-1]  # stored by MuJoCo when actdim == 1; ignored otherwise

    def __enter__(self):
        self._previous = (mujoco.get_mjcb_passive(), mujoco.get_mjcb_act_dyn())
        mujoco.set_mjcb_passive(self.passive)
        mujoco.set_mjcb_act_dyn(self.act_dyn)
        return self

    def __exit__(self, *exc):
        mujoco.set_mjcb_passive(self._previous[0])
        mujoco.set_mjcb_act_dyn(self._previous[1])


def run_mujoco(tissue, forces):
    """(N+1, 2+n) states of the MuJoCo jaw under ``forces`` [N] held one step each."""
    model = mujoco.MjModel.from_xml_string(jaw_xml(tissue.n_internal))
    data = mujoco.MjData(model)
    n = tissue.n_internal
    xs = np.empty((len(forces) + 1, 2 + n))
    with TissueCallbacks(model, tissue) as cb:
        xs[0] = np.r_[data.qpos[0], data.qvel[0], data.act[cb.adr : cb.adr + n]]
        for k, u in enumerate(forces):
            data.ctrl[0] = u
            mujoco.mj_step(model, data)
            # the carrier adds nothing to the jaw: the motor's force is the whole actuation
            if n:
                assert data.actuator_force[cb.carrier] == 0.0
            assert data.qfrc_actuator[0] == u
            xs[k + 1] = np.r_[data.qpos[0], data.qvel[0], data.act[cb.adr : cb.adr + n]]
    return xs, cb.act_dyn_calls


def force_history(n, seed):
    """A squeeze that excites the dynamics: 30 N + 15 N at 2 Hz + 5 N of seeded noise per step."""
    t = H * np.arange(n)
    rng = np.random.default_rng(seed)
    return 30.0 + 15.0 * np.sin(2 * np.pi * 2.0 * t) + rng.uniform(-5.0, 5.0, n)


@pytest.mark.parametrize(
    "tissue",
    [
        tissues.make("qlv"),
        tissues.make("qlv", g=(0.6,), tau=(0.2,)),
        tissues.make("qlv", g=(0.1, 0.2, 0.3), tau=(0.02, 0.3, 3.0)),
        tissues.make("exponential"),
        tissues.make("kelvin-voigt", c=2.0),
        tissues.make("hunt-crossley"),
    ],
    ids=lambda t: f"{t.model}-{t.n_internal}",
)
def test_mujoco_rk4_with_user_activations_matches_the_numba_rk4(tissue):
    # Same ODE, same RK4 tableau and step; MuJoCo sums the stages in another order and
    # takes exp from another libm, so they agree to round-off: <= 1e-9 m is the issue's
    # crosscheck bound (measured ~1e-16 m); states z [N] to 1e-9 N.
    steps = 10000 if tissue.n_internal else 4000  # 1 s and 0.4 s at 0.1 ms
    forces = force_history(steps, seed=5)
    xm, calls = run_mujoco(tissue, forces)
    xn = D.simulate(tissue, forces, h=H, mass=2.0, damping=0.5)
    np.testing.assert_allclose(xm[:, 0], xn[:, 0], rtol=0, atol=1e-9)
    np.testing.assert_allclose(xm[:, 1], xn[:, 1], rtol=0, atol=1e-8)
    np.testing.assert_allclose(xm[:, 2:], xn[:, 2:], rtol=0, atol=1e-9)
    assert xn[:, 0].max() > 0.03  # a real squeeze (tens of mm), not a jaw at rest
    if tissue.n_internal:
        assert calls == 4 * steps  # act_dot at every RK4 stage: mj_forward + 3 in mj_RungeKutta
        assert np.abs(xn[:, 2:]).max() > 1.0  # the states carry newtons of memory


def test_user_dyntype_on_the_motor_itself_replaces_ctrl_by_act():
    # why the states need their own carrier: an actuator with dynamics applies gain * act
    model = mujoco.MjModel.from_xml_string(jaw_xml(0, motor_dyntype="user"))
    data = mujoco.MjData(model)
    previous = mujoco.get_mjcb_act_dyn()
    mujoco.set_mjcb_act_dyn(lambda m, d, i: 0.0)  # act held at 0
    try:
        data.ctrl[0] = 10.0
        mujoco.mj_step(model, data)
        assert data.actuator_force[0] == 0.0 and data.qvel[0] == 0.0  # ctrl is ignored
    finally:
        mujoco.set_mjcb_act_dyn(previous)
