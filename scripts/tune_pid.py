"""Tune the PID gains by PSO and by grid search on the same noise; print the comparison as JSON.

    python scripts/tune_pid.py [--seed 0] [--particles 16] [--iterations 20] [--points 8]
                               [--sample-period 1e-3] [--out result.json]
"""

from __future__ import annotations

import argparse
import json
import sys

from controllers.pso import DEFAULT_NOISE, compare_pso_grid
from graspsim.presets import Scenario


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--particles", type=int, default=16)
    p.add_argument("--iterations", type=int, default=20)
    p.add_argument("--points", type=int, default=8, help="grid points per gain")
    p.add_argument("--input-noise", type=float, default=DEFAULT_NOISE[0], help="[%%] of peak force")
    p.add_argument("--output-noise", type=float, default=DEFAULT_NOISE[1], help="[%%] of max position")
    p.add_argument("--sample-period", type=float, default=None, help="tune at this period [s]")
    p.add_argument("--out", default=None, help="also write the JSON here")
    a = p.parse_args(argv)
    result = compare_pso_grid(
        Scenario(),
        seed=a.seed,
        n_particles=a.particles,
        iterations=a.iterations,
        points_per_axis=a.points,
        noise=(a.input_noise, a.output_noise),
        sample_period=a.sample_period,
    )
    text = json.dumps(result, indent=2)
    print(text)
    if a.out:
        with open(a.out, "w") as fh:
            fh.write(text + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
