"""The paper's table and Figs. 2-6 (Sec. V); a thin wrapper of ``graspsim reproduce``.

    python scripts/reproduce.py [options of graspsim reproduce]
"""

from __future__ import annotations

import sys

from graspsim.cli import main

if __name__ == "__main__":
    sys.exit(main(["reproduce", *sys.argv[1:]]))
