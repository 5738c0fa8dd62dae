"""The analytic ODE against MuJoCo, largest deviation per signal; a thin wrapper of ``graspsim crosscheck``.

    python scripts/crosscheck.py [options of graspsim crosscheck]
"""

from __future__ import annotations

import sys

from graspsim.cli import main

if __name__ == "__main__":
    sys.exit(main(["crosscheck", *sys.argv[1:]]))
