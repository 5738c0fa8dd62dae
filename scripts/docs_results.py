"""Render the docs' results pages and the README's headline table from the committed results files.

    python scripts/docs_results.py           # write docs/results/generated/*.md, docs/figures/, README table
    python scripts/docs_results.py --check   # exit 1 if any of them differs from what the results files give

The library module is :mod:`graspsim.report.docs`.
"""

import sys

from graspsim.report.docs import main

if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
