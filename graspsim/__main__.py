"""``python -m graspsim``: the command line."""

from graspsim.cli import main

raise SystemExit(main())
