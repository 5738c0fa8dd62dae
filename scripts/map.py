"""Fig. 6 with honest statistics: the best controller over the input x output noise plane.

A thin wrapper of ``graspsim map``.

    python scripts/map.py [options of graspsim map]
"""

from __future__ import annotations

import sys

from graspsim.cli import main

if __name__ == "__main__":
    sys.exit(main(["map", *sys.argv[1:]]))
