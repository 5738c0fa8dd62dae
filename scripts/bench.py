"""Speed and memory figures of graspsim, one JSON object; a thin wrapper of ``graspsim bench``.

    python scripts/bench.py [options of graspsim bench]
"""

from __future__ import annotations

import sys

from graspsim.cli import main

if __name__ == "__main__":
    sys.exit(main(["bench", *sys.argv[1:]]))
