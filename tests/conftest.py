"""Shared fixtures: the paper scenario and a short grasp for quick structural checks."""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "disable")

import pytest  # noqa: E402

from graspsim.presets import Scenario  # noqa: E402
from graspsim.reference import ReferenceSpec  # noqa: E402

SHORT_REFERENCE = ReferenceSpec(hold_start=0.5, hold_end=1.0, ramp_down_end=1.5, corner_width=0.1, t_final=2.0)
"""A 2-s ramp-hold-ramp: the same shape as the paper's, a tenth of the steps."""


@pytest.fixture
def paper() -> Scenario:
    return Scenario()


@pytest.fixture
def short() -> Scenario:
    return Scenario(reference_spec=SHORT_REFERENCE)
