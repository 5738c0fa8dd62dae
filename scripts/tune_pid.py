"""PSO beside grid search for the PID gains (Sec. IV-A); a thin wrapper of ``graspsim tune-pid``.

    python scripts/tune_pid.py [--seed 0] [--particles 16] [--iterations 20] [--points 8] [--out out/tune_pid]
"""

from __future__ import annotations

import sys

from graspsim.cli import main

if __name__ == "__main__":
    sys.exit(main(["tune-pid", *sys.argv[1:]]))
