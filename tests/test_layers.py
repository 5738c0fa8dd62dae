"""The layer rules of the architecture page (docs/explanation/architecture.md), checked on the source.

Plants never import the loop; controllers never import the runner, the sweeps or a plant backend.
Every import counts, a function's local import too.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent

RULES = {
    "controllers": ("graspsim.runner", "graspsim.fastloop", "graspsim.experiments", "graspsim.plants",
                    "graspsim.commands", "graspsim.cli"),
    "graspsim/plants": ("graspsim.runner", "graspsim.fastloop", "graspsim.experiments", "graspsim.commands",
                        "graspsim.cli"),
}


def _imports(path: Path) -> set[str]:
    names = set()
    for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
        if isinstance(node, ast.Import):
            names.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names.add(node.module)
            names.update(f"{node.module}.{a.name}" for a in node.names)
    return names


@pytest.mark.parametrize("folder", sorted(RULES))
def test_layer_rules(folder):
    forbidden = RULES[folder]
    files = sorted((ROOT / folder).rglob("*.py"))
    assert files, folder
    broken = [f"{f.relative_to(ROOT)} imports {name}" for f in files for name in sorted(_imports(f))
              if any(name == bad or name.startswith(bad + ".") for bad in forbidden)]
    assert not broken, "\n".join(broken)


def test_the_rule_sees_a_forbidden_import(tmp_path):
    bad = tmp_path / "bad.py"
    bad.write_text("def f():\n    from graspsim.runner import run\n    return run\n")
    assert "graspsim.runner" in _imports(bad)
