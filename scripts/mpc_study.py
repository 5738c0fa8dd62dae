"""MPC's J against the prediction and applied horizons (Sec. V-E); a thin wrapper of ``graspsim mpc-study``.

    python scripts/mpc_study.py [options of graspsim mpc-study]
"""

from __future__ import annotations

import sys

from graspsim.cli import main

if __name__ == "__main__":
    sys.exit(main(["mpc-study", *sys.argv[1:]]))
