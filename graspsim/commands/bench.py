"""``graspsim bench``: one JSON object of speed and memory figures, each beside its baseline.

Times the compiled and the plain loops of every controller on both backends, MPC's solves,
batch rates, and (unless ``--skip-commands``) the wall time and peak memory of ``reproduce``,
``map`` and ``mismatch`` as subprocesses. Prints one JSON object; ``--out`` also writes it to
``bench.json`` in that folder. ``--quick`` checks the shape of the output, never a time.
"""

from __future__ import annotations

from pathlib import Path

from graspsim.commands.helptext import description, example

OUTPUT = "bench.json"
"""The file bench writes into ``--out``."""
EXAMPLE = "graspsim bench --quick --skip-commands --out out/bench"


def add_parser(sub):
    p = sub.add_parser("bench", help="measure speed and memory; print one JSON object",
                       description=description(__doc__), epilog=example(EXAMPLE))
    p.add_argument("--quick", action="store_true",
                   help="a 2-s grasp and tiny sweeps: checks the output's shape, for CI")
    p.add_argument("--skip-commands", action="store_true", help="skip timing `reproduce` and `map`")
    p.add_argument("--out", type=Path, help=f"output folder: also write the JSON to {OUTPUT} there")
    return p


def main(args) -> int:
    from graspsim.bench import REQUIRED_KEYS, bench
    from graspsim.commands.outputs import check_output_folder, print_json_result

    if args.out is not None:
        check_output_folder(args.out, OUTPUT)
    result = bench(quick=args.quick, skip_commands=args.skip_commands)
    missing = [k for k in REQUIRED_KEYS if k not in result]
    if missing:  # a benchmark that silently drops a figure is a broken benchmark
        raise RuntimeError(f"bench is missing keys {missing}")
    print_json_result(result, args.out, OUTPUT)
    return 0
