"""``graspsim train``: learn a linear grasp policy by Augmented Random Search, then benchmark it.

ARS (Mania, Guy and Recht, 2018) on a linear policy over the observation of the Gymnasium
environment ``graspsim/Grasp-v0`` (measurement, reference and preview, time, last command). Every
rollout is a whole 20-s grasp on the compiled loop, on a tissue drawn from the benchmark's patient
population (another draw than the ``patients`` task's own, which stays held out), at 5 %/5 % noise.
The seed fixes everything. Writes into ``--out``: ``policy.json`` (the file ``policy@path=FILE``
runs), ``learning_curve.csv`` and ``learning_curve.png``; then, unless ``--benchmark none``, scores
the policy with ``graspsim benchmark`` beside the built-ins (their stored runs are reused from
``--benchmark-out``). An interrupted training resumes from its checkpoint in ``--out``.
"""

from __future__ import annotations

import csv
import sys
from pathlib import Path

from graspsim.commands.argtypes import natural, number, percent, positive_int
from graspsim.commands.helptext import description, example

EXAMPLE = "graspsim train --rollouts 2000 --seed 0 --out out/train --benchmark quick"
CHECKPOINT = ".train_checkpoint.json"


def add_parser(sub):
    p = sub.add_parser("train", help="learn a linear policy by random search (ARS) and benchmark it",
                       description=description(__doc__), epilog=example(EXAMPLE))
    p.add_argument("--rollouts", type=positive_int, default=2000, help="training episodes in all (default 2000)")
    p.add_argument("--directions", type=positive_int, default=8, help="ARS's N, directions per iteration (default 8)")
    p.add_argument("--top", type=positive_int, default=4, help="ARS's b, best directions per step (default 4)")
    p.add_argument("--step-size", type=number, default=0.02, help="ARS's alpha (default 0.02)")
    p.add_argument("--exploration", type=number, default=0.02, help="ARS's nu, perturbation scale (default 0.02)")
    p.add_argument("--seed", type=natural, default=0, help="the search's seed (default 0)")
    p.add_argument("--preview", type=natural, default=10, help="future reference samples observed (default 10)")
    p.add_argument("--control-period", type=number, default=1e-3, help="seconds between actions (default 0.001)")
    p.add_argument("--input-noise", type=percent, default=5.0, help="training input noise, %% (default 5)")
    p.add_argument("--output-noise", type=percent, default=5.0, help="training output noise, %% (default 5)")
    p.add_argument("--threads", type=positive_int, default=2,
                   help="threads running rollouts (default 2; the compiled loop releases the GIL)")
    p.add_argument("--out", type=Path, default=Path("out/train"), help="output folder (default out/train)")
    p.add_argument("--benchmark", choices=("quick", "full", "none"), default="quick",
                   help="score the policy on the benchmark afterwards (default quick)")
    p.add_argument("--benchmark-out", type=Path, default=Path("out/benchmark"),
                   help="the benchmark's folder and result store (default out/benchmark)")
    return p


def main(args) -> int:
    from graspsim.commands.outputs import atomic_dir, check_output_dir
    from graspsim.controllers.policy.observation import ObservationLayout
    from graspsim.learning.ars import ARSSettings, train
    from graspsim.learning.curve import plot_curve

    layout = ObservationLayout(preview=args.preview, control_period=args.control_period)
    settings = ARSSettings(rollouts=args.rollouts, directions=args.directions, top=args.top,
                           step_size=args.step_size, exploration=args.exploration, seed=args.seed,
                           input_noise=args.input_noise, output_noise=args.output_noise, threads=args.threads,
                           layout=layout)
    out = check_output_dir(args.out)
    out.mkdir(parents=True, exist_ok=True)
    print(f"train: ARS, {settings.iterations} iterations x {2 * settings.directions} rollouts "
          f"({settings.iterations * 2 * settings.directions} grasps), seed {settings.seed}", file=sys.stderr)

    def progress(row):
        print(f"train: iteration {row['iteration']:4d}, {row['rollouts']:6d} rollouts: geometric-mean J = "
              f"{row['geomean_J']:.4e}, {row['diverged']} diverged", file=sys.stderr)

    result = train(settings, progress=progress, checkpoint=out / CHECKPOINT)
    with atomic_dir(out) as tmp:
        result.policy.save(tmp / "policy.json")
        with open(tmp / "learning_curve.csv", "w", newline="") as fh:
            w = csv.DictWriter(fh, fieldnames=list(result.curve[0]))
            w.writeheader()
            w.writerows(result.curve)
        plot_curve(result.curve, tmp / "learning_curve.png")
    (out / CHECKPOINT).unlink(missing_ok=True)
    print(f"wrote {out}/policy.json, learning_curve.csv, learning_curve.png ({result.rollouts} rollouts in "
          f"{result.wall_time_s:.0f} s, {60 * result.rollouts / max(result.wall_time_s, 1e-9):.0f} per minute)",
          file=sys.stderr)
    if args.benchmark == "none":
        return 0
    from graspsim.cli import build_parser

    argv = ["benchmark", "--controller", f"policy@path={(out / 'policy.json').resolve()}",
            "--out", str(args.benchmark_out)] + (["--quick"] if args.benchmark == "quick" else [])
    bench_args = build_parser().parse_args(argv)
    return int(bench_args._main(bench_args) or 0)
