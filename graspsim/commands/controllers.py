"""``graspsim controllers``: every controller name, where it comes from, and what it is.

The names are the built-ins of :mod:`graspsim.controllers` and the entry points of the
``graspsim.controllers`` group of every installed package; ``--controller package.module:Class``
reaches any other class with ``reset(scenario)`` and ``act(t, y)`` without registering it.
``--options`` also lists each controller's options (``--set KEY=VALUE``, ``NAME@KEY=VALUE``).
"""

from __future__ import annotations

import inspect
import json

from graspsim.commands.helptext import description, example

EXAMPLE = "graspsim controllers --json"


def add_parser(sub):
    p = sub.add_parser("controllers", help="list every controller name with its origin (built-in, entry point)",
                       description=description(__doc__), epilog=example(EXAMPLE))
    p.add_argument("--options", action="store_true", help="also list each controller's options")
    p.add_argument("--json", action="store_true", help="one JSON object: {name: {origin, summary, options}}")
    return p


def listing(with_options: bool = False) -> dict[str, dict]:
    """{name: {"origin", "summary"[, "options"]}} of every registered name (built-ins first)."""
    from graspsim.controllers.core.base import available, controller_class, origin
    from graspsim.controllers.core.options import describe

    out = {}
    for name in available():
        entry = {"origin": origin(name)}
        try:
            cls = controller_class(name)
            doc = inspect.getdoc(cls) or ""
            entry["summary"] = doc.strip().splitlines()[0] if doc.strip() else ""
            if with_options:
                entry["options"] = describe(name)
        except Exception as exc:  # an entry point that does not load: listed with the reason
            entry["summary"] = f"(does not load: {exc})"
        out[name] = entry
    return out


def main(args) -> int:
    table = listing(args.options)
    if args.json:
        print(json.dumps(table, indent=1))
        return 0
    width = max(len(n) for n in table)
    for name, e in table.items():
        print(f"{name:<{width}}  {e['origin']:<10}  {e['summary']}")
        for line in e.get("options", []):
            print(f"{'':<{width}}    {line}")
    return 0
