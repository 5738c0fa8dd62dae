"""Convergence of fldb-adaptive's estimator per noise level; a thin wrapper of ``graspsim identify``.

    python scripts/identify.py --alpha 60 --model-alpha 25 --out out/identify [options of graspsim identify]
"""

from __future__ import annotations

import sys

from graspsim.cli import main

if __name__ == "__main__":
    sys.exit(main(["identify", *sys.argv[1:]]))
