"""Model predictive control (Sec. IV-D): the nominal MPC (:mod:`.nominal`), the adaptive MPC
that plans on the learned tissue (:mod:`.adaptive`), the robust scenario-tree MPC
(:mod:`.robust`) with its Newton SQP (:mod:`.tree_sqp`), and the kinematic tables of a
re-plan on a changing model (:mod:`.model_windows`)."""
