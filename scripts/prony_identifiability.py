"""Which Prony terms can the paper's ramp-hold-ramp tell apart in 20 s? (graspsim.experiments.prony)

    python scripts/prony_identifiability.py                       # 5 terms, tau 0.1..10 s, 5 % noise
    python scripts/prony_identifiability.py --taus 0.5,5 --g 0.3,0.2 --noise 1 --out out/prony.json
"""

import argparse
import json
import sys
from pathlib import Path

from graspsim.experiments import prony
from graspsim.presets import Scenario


def _floats(text: str) -> list[float]:
    try:
        return [float(v) for v in text.split(",")]
    except ValueError:
        raise argparse.ArgumentTypeError(f"got {text!r}; allowed: comma-separated numbers") from None


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="prony_identifiability", allow_abbrev=False, description=__doc__.split("\n")[0],
                                 epilog="example: python scripts/prony_identifiability.py --noise 1")
    ap.add_argument("--taus", type=_floats, default=[0.1, 0.316, 1.0, 3.16, 10.0],
                    help="the basis' time constants in s, comma-separated (default 0.1,0.316,1,3.16,10)")
    ap.add_argument("--g", type=_floats, default=None,
                    help="the fractions where the information is evaluated (default 0.5 / terms each)")
    ap.add_argument("--noise", type=float, default=5.0, help="input and output noise in %% (default 5)")
    ap.add_argument("--out", type=Path, default=None, help="also write the result as JSON to this file")
    args = ap.parse_args(argv)
    g = args.g if args.g is not None else [0.5 / len(args.taus)] * len(args.taus)
    result = prony.information(Scenario(), args.taus, g, args.noise)
    print("\n".join(prony.summary_lines(result)))
    if args.out is not None:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        tmp = args.out.with_suffix(args.out.suffix + ".tmp")
        tmp.write_text(json.dumps(result, indent=1))
        tmp.replace(args.out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
