"""``graspsim bench``: one JSON object of speed and memory figures, each beside its baseline."""

from __future__ import annotations

from pathlib import Path


def add_parser(sub):
    p = sub.add_parser("bench", help="measure speed and memory; print one JSON object")
    p.add_argument("--quick", action="store_true", help="a 2-s grasp and tiny sweeps: checks the output's shape, for CI")
    p.add_argument("--skip-commands", action="store_true", help="skip timing `reproduce` and `map`")
    p.add_argument("--out", type=Path, help="also write the JSON to this file")
    return p


def main(args) -> int:
    from graspsim.bench import REQUIRED_KEYS, bench
    from graspsim.commands.common import check_output_file, print_json_result

    check_output_file(args.out)
    result = bench(quick=args.quick, skip_commands=args.skip_commands)
    missing = [k for k in REQUIRED_KEYS if k not in result]
    if missing:  # a benchmark that silently drops a figure is a broken benchmark
        raise RuntimeError(f"bench is missing keys {missing}")
    print_json_result(result, args.out)
    return 0
