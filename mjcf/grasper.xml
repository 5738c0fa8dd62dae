<!--
  The grasper jaw of the paper (Fig. 1, Eq. 1): a lumped mass on a slide joint
  pressing into tissue. Values are the liver defaults of Sec. V; graspsim sets
  mass, damping, actuator limit and timestep from its validated parameters when
  it loads this file, so the numbers here are for people reading the model.

  * joint damping d = 0.5 kg/s is MuJoCo's passive viscous force -d qvel;
  * the exponential tissue force alpha (exp(beta p) - 1) is not a MuJoCo element:
    graspsim adds it in the passive-force callback (mjcb_passive), evaluated at
    every RK4 stage; userdata carries (tag, alpha, beta) for that callback;
  * the motor is force-limited to +-50 N (the actuator limit of Sec. V);
  * gravity off, RK4, 0.1 ms: the paper's conditions, not MuJoCo's defaults;
  * stages this model does not use (contacts, constraints, sensors) are disabled.
-->
<mujoco model="grasper">
  <compiler angle="radian"/>
  <option timestep="1e-4" integrator="RK4" gravity="0 0 0">
    <!-- nothing here collides or is constrained: skip those stages of every RK4 evaluation -->
    <flag contact="disable" constraint="disable" equality="disable" frictionloss="disable"
          limit="disable" warmstart="disable" filterparent="disable" midphase="disable"
          sensor="disable" island="disable"/>
  </option>
  <size nuserdata="3"/>
  <worldbody>
    <body name="jaw">
      <joint name="squeeze" type="slide" axis="1 0 0" damping="0.5" armature="0"/>
      <inertial pos="0 0 0" mass="2" diaginertia="1e-4 1e-4 1e-4"/>
      <geom name="jaw" type="box" size="0.01 0.005 0.01" rgba="0.7 0.7 0.75 1"
            contype="0" conaffinity="0" density="0"/>
    </body>
  </worldbody>
  <actuator>
    <motor name="grip" joint="squeeze" gear="1" ctrllimited="false"
           forcelimited="true" forcerange="-50 50"/>
  </actuator>
</mujoco>
