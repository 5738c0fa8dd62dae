"""Learning a controller here, with no deep-learning dependency: Augmented Random Search
(:mod:`graspsim.learning.ars`) on the linear policies of :mod:`graspsim.controllers.policy.linear`."""
