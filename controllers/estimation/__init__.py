"""Estimators: the state EKF of the model-based controllers (:mod:`.state_ekf`), online
identification of the tissue (:mod:`.identification`) and the joint EKF as a state estimator
(:mod:`.joint_estimate`)."""
