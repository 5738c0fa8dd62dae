"""Callables from observation to force, for the ``policy@function=...`` tests."""

import numpy as np


def feedforward(obs):
    """u = u_r: the normalized reference force (entry 4) times the peak."""
    return 50.0 * obs[4]


def two_values(obs):
    return np.array([1.0, 2.0])
