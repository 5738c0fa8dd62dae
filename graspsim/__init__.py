"""graspsim: a surgical grasper squeezing soft tissue, and controllers that track a grasp.

The physics of the paper (Eq. 1-5) written once (:mod:`graspsim.tissues.exponential`,
:mod:`graspsim.reference`, :mod:`graspsim.cost`), two plants behind one
interface (:mod:`graspsim.plants`), one closed-loop runner (:mod:`graspsim.runner`).
"""

from __future__ import annotations

__version__ = "0.1.0"
"""The one version source: pyproject.toml reads it (``[tool.setuptools.dynamic]``), the wheel's
metadata and ``graspsim --version`` carry it."""
