"""The learning agents' speed figures alone (``graspsim bench`` measures them among the rest):
one Gymnasium step at the 1-ms control period, one linear-policy grasp, ARS rollouts per minute.

    python scripts/bench_learning.py [--repeats N]
"""

import argparse
import json

from graspsim.bench.runs import learning_runs
from graspsim.bench.timing import machine
from graspsim.presets import Scenario

if __name__ == "__main__":
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--repeats", type=int, default=5)
    args = p.parse_args()
    out = learning_runs(Scenario(), repeats=args.repeats)
    out["machine"] = machine()
    print(json.dumps(out, indent=2))
