"""The documentation's numbers, rendered from results files: no number in the docs is typed.

Each results file is written by a graspsim command and committed under ``docs/``:

============================================ =============================================
source                                       made by (its ``command.txt``, or the file's own record)
============================================ =============================================
``docs/results/reproduce/results.json``      ``graspsim reproduce`` (and the figures beside it)
``docs/results/crosscheck/results.json``     ``graspsim crosscheck --json``
``docs/bench.json``                          ``graspsim bench --out docs``
``docs/results/benchmark/scorecard.json``    ``graspsim benchmark --out out/benchmark``
``docs/results/learning/``                   ``graspsim train`` at three budgets, then
                                             ``graspsim benchmark`` of the three policies
``docs/results/robustness/results.json``     ``graspsim mismatch`` of the learners and their twins
``docs/results/robust-tree/results.json``    ``graspsim mismatch`` of ``mpc-robust``, its twin and ``mpc``
``docs/results/relaxation/results.json``     ``graspsim mismatch`` of the memory learner on a QLV truth
``docs/results/horizon/``                    ``graspsim mismatch`` of the memory learner and its twin
                                             at three horizons on one cell (its ``results.csv`` too)
============================================ =============================================

:func:`generate` turns them into Markdown pages under ``docs/results/generated/`` (each
page says which command made its numbers), copies the reproduction's figures into
``docs/figures/`` and fills the README's headline table between the marker comments
:data:`README_START` and :data:`README_END`. :func:`check` says which of those outputs
differ from what is on disk (CI's ``--check``). A source that is missing renders as a page
saying so, never as stale numbers.

The pages are included into the site by MyST's ``{include}`` directive.

    >>> from graspsim.report.docs import fmt
    >>> fmt(6.2311e-4)
    '6.23e-4'
    >>> fmt(float("inf"))
    'diverged'
"""

from __future__ import annotations

import argparse
import itertools
import json
import math
import shlex
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from graspsim.report import api

README_START = "<!-- docs_results:reproduce-table:start -->"
README_END = "<!-- docs_results:reproduce-table:end -->"
"""The README's headline table lives between these two lines; the rest of the README is prose."""

CONDITION_TITLES = {
    "none": "no noise",
    "input": "5 % input",
    "output": "5 % output",
    "both": "5 % input and output",
}
"""Row titles of the paper's four noise conditions (the keys of ``results.json``'s table)."""

CONVENTION_TITLES = {
    "measured": "position term of J on the measured output (the paper preset)",
    "true": "position term of J on the true state",
}

GENERATED = Path("results") / "generated"
"""Where the pages go, relative to the docs folder."""


def fmt(x: float | None, digits: int = 3, *, sci: bool = False) -> str:
    """A number as the docs print it: ``digits`` significant digits, short exponent (always with ``sci``)."""
    if x is None:
        return "–"
    if isinstance(x, int) and not isinstance(x, bool):
        return str(x)
    x = float(x)
    if math.isnan(x):
        return "nan"
    if math.isinf(x):
        return "diverged"
    if x == 0.0:
        return "0"
    if not sci and 1e-2 <= abs(x) < 1e4:
        text = f"{x:.{digits}g}"
        return text
    mantissa, exponent = f"{x:.{digits - 1}e}".split("e")
    return f"{mantissa}e{int(exponent)}"


def ratio(x: float | None, digits: int = 2) -> str:
    """A ratio (to the paper's value, to a twin's), ``digits`` decimals."""
    if x is None:
        return "–"
    return "diverged" if math.isinf(float(x)) else f"{float(x):.{digits}f}"


def _read_json(path: Path) -> Any | None:
    return json.loads(path.read_text()) if path.is_file() else None


def command_of(results: Mapping[str, Any] | None, folder: Path, default: str) -> str:
    """The command that wrote a results file.

    Its own record first (a ``"command_line"`` entry, or ``config.command_line``), then
    ``command.txt`` beside it (written by ``scripts/docs_produce.sh``), else ``default``.
    """
    for holder in (results or {}, (results or {}).get("config") or {}):
        if isinstance(holder, Mapping) and isinstance(holder.get("command_line"), str):
            return holder["command_line"]
        argv = holder.get("argv") if isinstance(holder, Mapping) else None
        if isinstance(argv, list) and argv:
            return shlex.join(["graspsim", *map(str, argv)])
    beside = folder / "command.txt"
    if beside.is_file():
        return beside.read_text().strip()
    return default


def _made_by(command: str, source: str) -> str:
    return f"*Generated from `{source}`, written by `{command}`.*\n"


def _missing(source: str, command: str) -> str:
    return f"*No results file `{source}` yet: run `{command}` and `python scripts/docs_results.py`.*\n"


# --------------------------------------------------------------------------- reproduce


def reproduce_table(results: Mapping[str, Any], convention: str = "measured", *, ratios: bool = True) -> str:
    """Mean J per controller (columns) and noise condition (rows), the paper's ratio in brackets."""
    table = results["table"][convention]
    names = _controllers(results, table)
    head = "| condition | " + " | ".join(names) + " | ranking | paper's ranking |"
    rule = "|---" * (len(names) + 3) + "|"
    lines = [head, rule]
    for cond, block in _conditions(table):
        cells = []
        for name in names:
            e = block["controllers"].get(name)
            if e is None:
                cells.append("–")
                continue
            text = fmt(e["mean"], sci=True)
            if ratios and e.get("ratio") is not None:
                text += f" ({ratio(e['ratio'])})"
            cells.append(text)
        ranking = " < ".join(block["ranking"])
        paper = " < ".join(block.get("paper_ranking") or [])
        match = {True: " ✓", False: " ✗", None: ""}[block.get("ranking_matches")]
        lines.append(f"| {CONDITION_TITLES.get(cond, cond)} | " + " | ".join(cells)
                     + f" | {ranking} | {paper}{match} |")
    return "\n".join(lines) + "\n"


def reproduce_intervals(results: Mapping[str, Any], convention: str = "measured") -> str:
    """Mean J, its interval over seeds and the paper's single trial, one row per controller and condition."""
    table = results["table"][convention]
    names = _controllers(results, table)
    lines = ["| condition | controller | mean J | interval | seeds | paper | ratio |",
             "|---|---|---|---|---|---|---|"]
    for cond, block in _conditions(table):
        for name in names:
            e = block["controllers"].get(name)
            if e is None:
                continue
            lines.append(f"| {CONDITION_TITLES.get(cond, cond)} | {name} | {fmt(e['mean'], sci=True)} | "
                         f"[{fmt(e['low'], sci=True)}, {fmt(e['high'], sci=True)}] | {e['n']} | "
                         f"{fmt(e.get('paper'), 4, sci=True)} | {ratio(e.get('ratio'))} |")
    return "\n".join(lines) + "\n"


def _conditions(table: Mapping[str, Any]) -> list[tuple[str, Any]]:
    """The conditions in the paper's order (none, input, output, both), any others after."""
    known = [(c, table[c]) for c in CONDITION_TITLES if c in table]
    return known + [(c, b) for c, b in table.items() if c not in CONDITION_TITLES]


def _controllers(results: Mapping[str, Any], table: Mapping[str, Any]) -> list[str]:
    """The controllers in the order the run was given them (its configuration), any others after."""
    names: list[str] = [c.get("label") or c.get("name") for c in
                        ((results.get("config") or {}).get("table") or {}).get("controllers") or []]
    for block in table.values():
        for name in block["controllers"]:
            if name not in names:
                names.append(name)
    return names


def reproduce_map(results: Mapping[str, Any], convention: str = "measured") -> str:
    """The Fig. 6 map of the run: the winner per noise cell, cells won, and the paper's claims."""
    m = results.get("map")
    if not m:
        return "*This run drew no map (`--map-seeds 0`).*\n"
    cells = m.get(f"cells_{convention}") or []
    levels = m.get("levels") or {}
    ins, outs = levels.get("input_noise") or [], levels.get("output_noise") or []
    lines = [(f"{len(ins)} × {len(outs)} noise levels, {len(m.get('seeds') or [])} seeds per cell; "
             f"winner per cell ({m.get('paired_test', 'paired test')}, α = {fmt(m.get('alpha'))}; "
             "* marks a winner that is not significant):"), ""]
    if cells and ins and outs:
        grid = {(float(c["input_noise"]), float(c["output_noise"])): c for c in cells}
        lines.append("| input \\ output noise | " + " | ".join(f"{fmt(o)} %" for o in outs) + " |")
        lines.append("|---" * (len(outs) + 1) + "|")
        for i in ins:
            row = []
            for o in outs:
                c = grid.get((float(i), float(o)))
                row.append("–" if c is None else f"{c['winner']}{'' if c.get('significant') else '*'}")
            lines.append(f"| {fmt(i)} % | " + " | ".join(row) + " |")
        lines.append("")
        won: dict[str, int] = {}
        for c in cells:
            won[c["winner"]] = won.get(c["winner"], 0) + 1
        cover = m.get(f"coverage_{convention}") or {}
        names = list(cover) or sorted(won)
        lines += ["| controller | cells won | best or within 10 % of the best |", "|---|---|---|"]
        for name in names:
            within = (cover.get(name) or {}).get("within")
            lines.append(f"| {name} | {won.get(name, 0)} of {len(cells)} | "
                         f"{'–' if within is None else f'{within} of {len(cells)}'} |")
        lines.append("")
    claims = m.get(f"claims_{convention}") or {}
    if claims:
        lines += ["| claim of the paper | definition | holds |", "|---|---|---|"]
        for name, claim in claims.items():
            verdict = {True: "yes", False: "no", None: "not evaluated"}[claim.get("holds")]
            definition = str(claim.get("definition", "")).replace("|", "/")
            lines.append(f"| {name.replace('_', ' ')} | {definition} | {verdict} |")
    return "\n".join(lines) + "\n"


def reproduce_pages(results: Mapping[str, Any] | None, command: str, source: str) -> dict[str, str]:
    """The reproduction's pages: the headline table, both conventions with intervals, the map."""
    if results is None:
        miss = _missing(source, command)
        return {"reproduce_table.md": miss, "reproduce_true.md": miss, "reproduce_intervals.md": miss,
                "reproduce_map.md": miss, "reproduce_about.md": miss}
    seeds = results.get("seeds") or []
    about = (f"{len(seeds)} seeds per controller and condition; {results.get('interval', 'interval over seeds')}. "
             f"Package versions: " + ", ".join(f"{k} {v}" for k, v in (results.get("versions") or {}).items()
                                               if k in ("graspsim", "numpy", "numba", "casadi", "mujoco")) + ".\n")
    made = _made_by(command, source)
    return {
        "reproduce_table.md": made + "\n" + reproduce_table(results, "measured"),
        "reproduce_true.md": made + "\n" + reproduce_table(results, "true", ratios=False),
        "reproduce_intervals.md": made + "\n" + reproduce_intervals(results, "measured"),
        "reproduce_map.md": made + "\n" + reproduce_map(results),
        "reproduce_about.md": made + "\n" + about,
    }


def readme_block(results: Mapping[str, Any] | None, command: str) -> str:
    """The README's headline table (measured convention, ratios to the paper)."""
    if results is None:
        return f"*Run `{command}` and `python scripts/docs_results.py` for this table.*\n"
    return (reproduce_table(results, "measured")
            + f"\nMean J of Eq. 4 over {len(results.get('seeds') or [])} seeds (ratio to the paper's value in "
            f"brackets); generated from `docs/results/reproduce/results.json`, written by `{command}`.\n")


# --------------------------------------------------------------------------- crosscheck


def crosscheck_page(results: Mapping[str, Any] | None, command: str, source: str) -> str:
    """Largest deviation of MuJoCo from the ODE per controller, beside the acceptance bounds."""
    if results is None:
        return _missing(source, command)
    tol = results.get("tolerance", {})
    lines = [_made_by(command, source), "",
             (f"Noise {fmt(results.get('input_noise'))} % input, {fmt(results.get('output_noise'))} % output, "
             f"seed {results.get('seed')}, tissue `{(results.get('tissue') or {}).get('model', 'exponential')}`; "
             f"bounds {fmt(tol.get('position_m'))} m and {fmt(tol.get('velocity_m_s'))} m/s."), "",
             "| controller | max abs dx1 [m] | max abs dx2 [m/s] | max abs du [N] | relative dJ | within bounds |",
             "|---|---|---|---|---|---|"]
    for r in results.get("rows", []):
        lines.append(f"| {r['controller']} | {fmt(r['position'])} | {fmt(r['velocity'])} | "
                     f"{fmt(r['applied_force'])} | {fmt(r['cost_rel'])} | {'yes' if r['ok'] else 'no'} |")
    return "\n".join(lines) + "\n"


# --------------------------------------------------------------------------- calibration


def _pct(x: float) -> str:
    return f"{100 * x:+.2f} %"


def calibration_page(studies: Sequence[tuple[str, Mapping[str, Any]]], command: str, source: str,
                     default_walk: Sequence[float]) -> str:
    """The joint EKF's consistency per random walk of ln alpha, ln beta and noise level, from
    ``graspsim identify --prior-draws`` results: ANEES of the state, the parameters and both against
    the dimension, the fraction of samples inside the 95 % chi-square interval, the +-2 sigma
    coverage, convergence and the final bias; ``default_walk`` marks the shipped default."""
    if not studies:
        return _missing(source, command)
    first = studies[0][1]["config"]
    lines = [_made_by(command, source),
             f"`fldb-adaptive` with the joint EKF on the paper's liver, {len(first['seeds'])} seeds per noise "
             "level (the same level on input and output), each seed's believed α, β drawn from the filter's "
             "prior about the truth (`--prior-draws`); convergence is within "
             f"{100 * first['tolerance']:g} % of the truth. ANEES: the average over the seeds of the normalized "
             "estimation error squared, whose value for a consistent filter is its dimension n (2, 2 and 4), "
             "with the share of samples inside the 95 % interval of that average; ±2σ: the share of samples "
             "whose band holds the truth (0.95 for a consistent filter).", "",
             "| walk of ln α, ln β [1/√s] | noise % | ANEES state (n = 2) | ANEES parameters (n = 2) | "
             "ANEES joint (n = 4) | ±2σ coverage α / β | converged | median time [s] | final bias α / β |",
             "|---|---|---|---|---|---|---|---|---|"]
    for _, res in studies:
        walk = tuple(res["config"]["estimator_settings"]["walk_std"])
        label = f"{walk[0]:g}" + (" (default)" if walk == tuple(default_walk) else "")
        for lvl in res["levels"]:
            ne = lvl["nees"]
            cells = [f"{ne[b]['mean_anees']:.3g} ({100 * ne[b]['inside']:.0f} %)"
                     for b in ("state", "parameters", "joint")]
            cov = [sum(r["covered_2sigma"][k] for r in lvl["runs"]) / len(lvl["runs"]) for k in ("alpha", "beta")]
            t = lvl["median_convergence_s"]
            when = "never (not every seed)" if t is None else f"{t:.3g}"
            fe = lvl["final_error"]
            lines.append(f"| {label} | {lvl['noise_pct']:g} | {' | '.join(cells)} | {cov[0]:.2f} / {cov[1]:.2f} | "
                         f"{lvl['converged']}/{len(lvl['runs'])} | {when} | "
                         f"{_pct(fe['alpha']['bias'])} ± {100 * fe['alpha']['standard_error']:.2f} / "
                         f"{_pct(fe['beta']['bias'])} ± {100 * fe['beta']['standard_error']:.2f} |")
    versions = sorted({res["config"].get("version") for _, res in studies} - {None})
    if versions:
        lines += ["", "Measured by " + ", ".join(versions) + "."]
    return "\n".join(lines) + "\n"


# --------------------------------------------------------------------------- bench


def _flatten(d: Mapping[str, Any], prefix: str = "") -> list[tuple[str, Any]]:
    out: list[tuple[str, Any]] = []
    for k, v in d.items():
        key = f"{prefix}.{k}" if prefix else str(k)
        if isinstance(v, Mapping):
            out += _flatten(v, key)
        elif isinstance(v, (int, float, str, bool)) or v is None:
            out.append((key, v))
    return out


BENCH_SKIP = ("machine", "versions", "over_floors")


def bench_page(bench: Mapping[str, Any] | None, command: str, source: str) -> str:
    """Every figure of ``graspsim bench``'s JSON, by key, and the machine it ran on."""
    if bench is None:
        return _missing(source, command)
    lines = [_made_by(command, source), ""]
    if bench.get("quick"):
        lines += ["**This file is from `--quick` (a shape check): its times mean nothing.**", ""]
    machine = bench.get("machine") or {}
    versions = bench.get("versions") or {}
    if machine or versions:
        lines.append("Machine: " + ", ".join(f"{k} {v}" for k, v in machine.items()) + ".  ")
        lines.append("Versions: " + ", ".join(f"{k} {v}" for k, v in versions.items()) + ".")
        lines.append("")
    of = bench.get("over_floors")
    if of:
        fl = of["floors_s"]
        lines += [f"Floors of this run: bare `mj_step` {fmt(fl['mj_step'])} s, compiled ODE RK4 {fmt(fl['ode_rk4'])} s "
                  f"(the bench grasp's steps, no controller). The targets were set on a machine whose `mj_step` "
                  f"floor is {fmt(of['reference_mj_step_s'])} s; here each is scaled by "
                  f"{fmt(fl['mj_step'] / of['reference_mj_step_s'])}. Every timing's ratio to both floors "
                  "is in the JSON (`over_floors.ratios`), for comparing machines.", "",
                  "| target | measured | target here | met |", "|---|---|---|---|"]
        lines += [f"| `{path}` | {fmt(t['value'])} | {fmt(t['target'])} | {'yes' if t['met'] else 'no'} |"
                  for path, t in of["targets"].items()]
        lines.append("")
    lines += ["| figure | value |", "|---|---|"]
    for key, value in _flatten({k: v for k, v in bench.items() if k not in BENCH_SKIP}):
        if isinstance(value, bool) or value is None:
            text = str(value).lower()
        elif isinstance(value, (int, float)):
            text = fmt(value)
        else:
            text = str(value).replace("|", "\\|")
        lines.append(f"| `{key}` | {text} |")
    return "\n".join(lines) + "\n"


# --------------------------------------------------------------------------- figures


def figures_page(folder: Path, command: str, figures_dir: Path, docs: Path) -> tuple[str, dict[Path, bytes]]:
    """The reproduction's figures: copied into ``docs/figures/`` and listed with the command that drew them."""
    copies: dict[Path, bytes] = {}
    lines = []
    for png in sorted(folder.glob("*.png")):
        target = figures_dir / png.name
        copies[target] = png.read_bytes()
        # "/" is the docs' source folder to Sphinx, wherever the page is included
        rel = "/" + target.relative_to(docs).as_posix()
        lines += [f"```{{figure}} {rel}", f":alt: {png.stem}", "",
                  f"`{png.name}`, drawn by `{command}`.", "```", ""]
    if not lines:
        return "*No figures yet.*\n", copies
    return "\n".join(lines), copies



# --------------------------------------------------------------------------- from the code itself


def field_docs(cls: type) -> dict[str, str]:
    """The attribute docstrings of a dataclass (the string literal under each field), by field name."""
    import ast
    import inspect
    import textwrap

    tree = ast.parse(textwrap.dedent(inspect.getsource(cls)))
    body = tree.body[0].body  # type: ignore[attr-defined]
    docs: dict[str, str] = {}
    for node, after in itertools.pairwise(body):
        if (isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name)
                and isinstance(after, ast.Expr) and isinstance(after.value, ast.Constant)
                and isinstance(after.value.value, str)):
            docs[node.target.id] = _plain(after.value.value)
    return docs


def _plain(doc: str) -> str:
    """A docstring as one Markdown line: reST literals as Markdown ones, no tracker references."""
    import re

    text = " ".join(doc.split()).replace("``", "`")
    return re.sub(r"\s*\(issue \d+[^)]*\)", "", text)


def _value(v: Any) -> str:
    if isinstance(v, bool) or v is None:
        return f"`{v}`"
    if isinstance(v, (int, float)):
        return fmt(v, 4)
    return f"`{v}`"


def dataclass_table(obj: Any, title: str = "field") -> str:
    """One row per field of a dataclass instance: name, value, the field's docstring."""
    from dataclasses import fields

    docs = field_docs(type(obj))
    lines = [f"| {title} | value | meaning |", "|---|---|---|"]
    for f in fields(obj):
        lines.append(f"| `{f.name}` | {_value(getattr(obj, f.name))} | {docs.get(f.name, '').replace('|', '/')} |")
    return "\n".join(lines) + "\n"


def parameters_page() -> str:
    """The paper's model, task and conventions as the code's defaults hold them (the ``paper`` preset)."""
    from graspsim.presets import Scenario

    s = Scenario()
    t = s.tissue
    derived = [
        ("x_max: the position the peak force holds, ln(1 + F/alpha)/beta", t.max_position * 1e3, "mm"),
        ("velocity scale of Sec. V", t.max_velocity * 1e3, "mm/s"),
        ("hold position x1r on [hold_start, hold_end]", s.reference.hold_position * 1e3, "mm"),
        ("rho of Eq. 25, (x_max / peak force)^2", s.task_weights.control, "1/(N^2 s)"),
        ("samples in a run", s.n_samples, ""),
    ]
    out = [("*Generated from the defaults of `graspsim.presets.Scenario()` (the `paper` preset) by "
           "`python scripts/docs_results.py`.*"), "",
           "**Tissue (Eq. 1, liver), `graspsim.params.TissueParams`**", "", dataclass_table(t),
           "**Cost weights (Eq. 4, 25), `graspsim.params.CostWeights`**", "", dataclass_table(s.weights),
           "**Reference (Sec. II-B), `graspsim.reference.ReferenceSpec`**", "", dataclass_table(s.reference_spec),
           "**Conventions the paper leaves open, `graspsim.presets.Conventions`**", "",
           dataclass_table(s.conventions),
           "**Derived**", "", "| quantity | value | unit |", "|---|---|---|"]
    out += [f"| {name} | {fmt(v, 4)} | {unit} |" for name, v, unit in derived]
    return "\n".join(out) + "\n"


def _measured_by(card: Mapping[str, Any]) -> str:
    """``, measured by graspsim X src DIGEST`` from a scorecard's recorded version (its code's digest)."""
    return f", measured by {card['version']}" if card.get("version") else ""


def leaderboard_page(card: Mapping[str, Any] | None, command: str, source: str) -> str:
    """The built-ins' scorecard: one table per task (coverage, J/best, worst cell, wins, failures, safety, CPU)."""
    if card is None:
        return _missing(source, command)
    from graspsim.benchmark.render import COLUMNS, task_rows

    controllers = card["controllers"]
    lines = [_made_by(command, source),
             f"Backend {card['backend']}, damage threshold {card['damage_threshold_N']:g} N"
             f"{', quick sizes' if card.get('quick') else ''}; {card['sweep']['n_runs']} runs"
             f"{_measured_by(card)}. "
             "Coverage: cells where the controller is the best or within 10 % of the best by the one-sided "
             "paired Wilcoxon test (alpha 0.05); J/best: the geometric mean over the cells of its mean J over "
             "the cell's best.", ""]
    for t in card["tasks"]:
        lines += [f"### {t['task']} (version {t['version']})", "",
                  f"{t['summary']}; {t['size']}, paired by {'patient' if t['pairing'] == 'unit' else 'seed'}.", "",
                  "| " + " | ".join(COLUMNS) + " |", "|" + "|".join("---" for _ in COLUMNS) + "|"]
        lines += ["| " + " | ".join(row) + " |" for row in task_rows(t, controllers)]
        lines.append("")
    return "\n".join(lines)


LEARNER_RATIO = ("Ratio: the learner's mean J over its twin's (the same controller, estimator and re-plan "
                 "interval, its model the truth and its learning off); within: the ratio at most the factor.")
"""What the learners' robustness page's ratio is."""

TREE_RATIO = ("Ratio: the robust MPC's mean J over its twin's (the same controller, its scenario grid "
              "about the truth instead of the belief, with the same state estimator and re-plan interval); "
              "within: the ratio at most the factor. A diverged run makes its cell's mean infinite.")
"""What the fixed-grid robust MPC's page's ratio is."""

MEMORY_RATIO = ("Ratio: the learner's mean J over its twin's (the MPC on the truth's QLV law with the state "
                "EKF of its internal states, the same re-plan interval); within: the ratio at most the factor. "
                "The plain `mpc-adaptive` (no memory) has the same twin, so it is set against the same runs.")
"""What the memory learner's page's ratio is."""


GRID_MEANING = {("alpha_scale", "beta_scale"): "the truth over the model",
                ("relaxation", "tau_scale"): "the truth's relaxed fraction of the force, and its time constants "
                                             "over the QLV record's"}
"""What a mismatch map's two axes are, by their names (sorted)."""


def _axis(value: float) -> str:
    """A grid value for people: three significant digits, enough to tell apart the few log- or
    linearly spaced points of the sweeps' axes (the cells are still matched by their exact values)."""
    return f"{value:.3g}"


def robustness_page(results: Mapping[str, Any] | None, command: str, source: str, about: str = LEARNER_RATIO) -> str:
    """The learners (or the robust MPC) against their known-model twins over the mismatch map:
    coverage, median, worst cell and the failing cells, then each one's ratio per cell; the runs
    that did not end ok, per controller; ``about`` says what the ratio is."""
    if results is None:
        return _missing(source, command)
    # ratios to three decimals: 1.098 is within 10 %, "1.10" would not say
    goal = results.get("learning_measured") or {}
    scales = results["scales"]
    rows_ax, cols_ax = list(scales)[:2]
    rows, cols = scales[rows_ax], scales[cols_ax]
    noise = results["noise"]
    version = (results.get("config") or {}).get("version")
    lines = [_made_by(command, source),
             f"Truth grid {len(rows)} x {len(cols)} ({rows_ax.replace('_', ' ')} x {cols_ax.replace('_', ' ')}, "
             f"{GRID_MEANING.get(tuple(sorted((rows_ax, cols_ax))), 'the truth over the model')}), "
             f"{noise['input_noise']:g} % input and {noise['output_noise']:g} % output "
             f"noise, {len(results['seeds'])} seeds per cell, {results['sweep']['n_runs']} runs"
             + (f", measured by {version}" if version else "") + ". " + about, "",
             "| controller | twin | within | median | worst (cell) | failing cells |", "|---|---|---|---|---|---|"]
    for name, g in goal.items():
        # the worst cell in the page's axis order (a results file may hold its axes in another)
        finite = [r for r in g["ratios"] if not math.isnan(r["ratio"])]
        worst = max(finite, key=lambda r: r["ratio"]) if finite else None
        cell = f" ({_axis(worst[rows_ax])}, {_axis(worst[cols_ax])})" if worst else ""
        fails = [r for r in g["ratios"] if not (r["ratio"] <= g["factor"])]
        failing = ", ".join(f"({_axis(r[rows_ax])}, {_axis(r[cols_ax])}) {ratio(r['ratio'], 3)}"
                            for r in fails) or "none"
        pct = round((g["factor"] - 1) * 100)
        lines.append(f"| `{name}` | `{g['known']}` | {g['within']}/{g['cells']} within {pct:d} % | "
                     f"{ratio(g['median_ratio'], 3)} | {ratio(g['max_ratio'], 3)}{cell} | {failing} |")
    for name, g in goal.items():
        by = {(r[rows_ax], r[cols_ax]): r["ratio"] for r in g["ratios"]}
        lines += ["", f"### `{name}` over `{g['known']}`", "",
                  f"| {rows_ax.replace('_', ' ')} \\ {cols_ax.replace('_', ' ')} | "
                  + " | ".join(_axis(c) for c in cols) + " |",
                  "|---|" + "|".join("---" for _ in cols) + "|"]
        for rv in rows:
            cells = []
            for cv in cols:
                x = by.get((rv, cv))
                text = ratio(x, 3)
                cells.append(f"**{text}**" if x is not None and not (x <= g["factor"]) else text)
            lines.append(f"| {_axis(rv)} | " + " | ".join(cells) + " |")
    cpu, bad = results.get("cpu_per_run") or {}, results.get("not_ok") or []
    if cpu or bad:
        lines += ["", "### Every run", "",
                  "| controller | runs not ok (by status) | CPU s per run: median | mean | max |",
                  "|---|---|---|---|---|"]
        for name in list(cpu) + sorted({r["controller"] for r in bad} - set(cpu)):
            statuses: dict[str, int] = {}
            for r in bad:
                if r["controller"] == name:
                    statuses[r["status"]] = statuses.get(r["status"], 0) + 1
            told = ", ".join(f"{n} {k.replace('_', ' ')}" for k, n in sorted(statuses.items())) or "none"
            c = cpu.get(name, {})
            lines.append(f"| `{name}` | {told} | {fmt(c.get('median'))} | {fmt(c.get('mean'))} | {fmt(c.get('max'))} |")
    return "\n".join(lines) + "\n"


def twins_page(results: Mapping[str, Any] | None, rows: list[dict[str, str]], command: str, source: str) -> str:
    """Each learner against its twin on one cell, seed by seed: the mean J of both, their ratio, the
    seeds the learner wins and the one-sided paired t-test of "the learner's J is lower" (the
    no-free-lunch test's, ``tests/test_twins.py``), from the sweep's ``results.csv`` rows."""
    if results is None or not rows:
        return _missing(source, command)
    from scipy import stats

    cell = {ax: v[0] for ax, v in results["scales"].items()}
    noise = results["noise"]
    version = (results.get("config") or {}).get("version")
    where = ", ".join(f"{ax.replace('_', ' ')} {v:g}" for ax, v in cell.items())
    lines = [_made_by(command, source),
             f"One truth ({where}), {noise['input_noise']:g} % input and {noise['output_noise']:g} % output noise, "
             f"{len(results['seeds'])} paired seeds (the same noise streams for both)"
             + (f", measured by {version}" if version else "") + ". J is the measured cost of Eq. 4; p is the "
             "one-sided paired t-test of the learner's J being lower than its twin's.", "",
             "| learner | twin | J learner | J twin | ratio | seeds the learner wins | p |",
             "|---|---|---|---|---|---|---|"]
    for name, g in (results.get("learning_measured") or {}).items():
        by = {c: {int(r["seed"]): float(r["J_measured"]) for r in rows if r["controller"] == c}
              for c in (name, g["known"])}
        seeds = sorted(set(by[name]) & set(by[g["known"]]))
        if not seeds:  # no paired runs (yet): the pair's row says so rather than guess
            lines.append(f"| `{name}` | `{g['known']}` | – | – | – | 0/0 | – |")
            continue
        jl = [by[name][s] for s in seeds]
        jt = [by[g["known"]][s] for s in seeds]
        ml, mt = sum(jl) / len(jl), sum(jt) / len(jt)
        wins = sum(a < b for a, b in zip(jl, jt))
        p = float(stats.ttest_rel(jl, jt, alternative="less").pvalue) if len(seeds) > 1 else float("nan")
        lines.append(f"| `{name}` | `{g['known']}` | {fmt(ml, 4, sci=True)} | {fmt(mt, 4, sci=True)} | "
                     f"{ratio(ml / mt, 3)} | {wins}/{len(seeds)} | {fmt(p)} |")
    return "\n".join(lines) + "\n"


def protocol_speed_page(bench: Mapping[str, Any] | None, command: str, source: str) -> str:
    """Seconds per 20-s run of an external controller by ``act(t, y)`` and by a compiled law."""
    speeds = (bench or {}).get("protocol_run_s")
    if not speeds:
        return _missing(source, command)
    ratio_ = (bench or {}).get("protocol_act_over_compiled")
    return (_made_by(command, source) + "\n| way | seconds per 20-s run (200,000 samples) |\n|---|---|\n"
            f"| `act(t, y)` at every sample (Python loop) | {fmt(speeds['act'])} |\n"
            f"| a compiled law of a built-in kind (compiled loop) | {fmt(speeds['compiled'])} |\n\n"
            f"The compiled law is {fmt(ratio_)} times faster.\n")


LEARNING_BASELINES = ("fldb", "mpc", "mpc-adaptive")
"""The built-ins the learned policies are set against on the learning page."""


def learning_page(folder: Path, command: str, source: str) -> str:
    """The learned policies at each training budget against FLDB, MPC and adaptive MPC, per task."""
    card = _read_json(folder / "scorecard.json")
    budgets = sorted(int(p.stem.split("-")[1]) for p in folder.glob("policy-*.json"))
    if card is None or not budgets:
        return _missing(source, command)
    labels = {}
    for b in budgets:
        label = next((c for c in card["controllers"] if c.startswith("policy@") and c.endswith(f"policy-{b}.json")),
                     None)
        if label is not None:
            rows = _csv_rows(folder / f"learning_curve-{b}.csv")
            labels[label] = int(rows[-1]["rollouts"]) if rows else b  # the rollouts run: whole iterations
    made = (_made_by(command, source) if "\n" not in command else
            f"*Generated from `{source}`, written by:*\n\n```bash\n{command}\n```\n")
    lines = [made,
             f"{'Quick sizes' if card.get('quick') else 'Full sizes'}, backend {card['backend']}{_measured_by(card)}. "
             "Each policy is the linear policy that `graspsim train` learned with the budget shown "
             "(rollouts: 20-s grasps on tissues of the training population; seed 0). J/best is the geometric mean "
             "over the task's cells of the controller's mean J over the cell's best (1 = the best everywhere); "
             "coverage counts the cells where it is the best or within 10 % of it.", "",
             "| budget (rollouts) | evaluation J at the start | at the end |", "|---|---|---|"]
    for b in budgets:
        rows = _csv_rows(folder / f"learning_curve-{b}.csv")
        if rows:
            lines.append(f"| {rows[-1]['rollouts']} | {fmt(float(rows[0]['geomean_J']))} | "
                         f"{fmt(float(rows[-1]['geomean_J']))} |")
    lines += ["", "J/best (coverage) per task:", ""]
    names = [c for c in LEARNING_BASELINES if c in card["controllers"]] + list(labels)
    lines += _ratio_table(card, names, [f"policy, {labels[c]} rollouts" if c in labels else f"`{c}`" for c in names])
    sb3 = _read_json(folder / "sb3_scorecard.json")
    if sb3 is not None:
        agent = next((c for c in sb3["controllers"] if c.startswith("policy@function=")), None)
        if agent is not None:
            names = [c for c in LEARNING_BASELINES if c in sb3["controllers"]] + [agent]
            cmd = (folder / "sb3_command.txt").read_text().strip() if (folder / "sb3_command.txt").is_file() else ""
            other = (" This scorecard was measured by another source than the table above, so its built-ins' "
                     "figures may differ from the ones above; compare the agent with the built-ins of its own table."
                     if sb3.get("version") != card.get("version") else "")
            lines += ["", f"The Stable-Baselines3 agent of `examples/sb3/`, "
                          f"{'quick sizes' if sb3.get('quick') else 'full sizes'}{_measured_by(sb3)}.{other} "
                          "J/best (coverage), made by:", "",
                      f"```bash\n{cmd}\n```", ""]
            lines += _ratio_table(sb3, names, [f"`{c}`" for c in names])
    return "\n".join(lines) + "\n"


def _ratio_table(card: Mapping[str, Any], names: list[str], titles: list[str]) -> list[str]:
    """Rows: per task, each controller's geometric-mean J/best and its coverage."""
    head = ["task"] + titles
    lines = ["| " + " | ".join(head) + " |", "|" + "|".join("---" for _ in head) + "|"]
    for t in card["tasks"]:
        per = t["per_controller"]
        cells = [f"{fmt(per[c]['geomean_ratio'])} ({per[c]['coverage']}/{per[c]['cells']})" for c in names]
        lines.append(f"| {t['task']} | " + " | ".join(cells) + " |")
    return lines


def _csv_rows(path: Path):
    import csv

    if not path.is_file():
        return []
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


def controllers_page() -> str:
    """Every built-in controller: its name, its module and the first line of its docstring."""
    from graspsim.controllers.core.base import builtins, controller_class

    lines = [("*Generated from the controller registry (`graspsim.controllers.core.base.builtins()`) by "
             "`python scripts/docs_results.py`.*"), "",
             "| name | module | what it is |", "|---|---|---|"]
    for name in builtins():
        cls = controller_class(name)
        doc = (cls.__doc__ or "").strip().splitlines()
        lines.append(f"| `{name}` | `{cls.__module__}` | {_plain(doc[0] if doc else '').replace('|', '/')} |")
    return "\n".join(lines) + "\n"


# --------------------------------------------------------------------------- driver


def generate(docs: Path, readme: Path | None = None) -> dict[Path, bytes]:
    """Every output (path -> content) rendered from the results files under ``docs``."""
    docs = Path(docs)
    out_dir = docs / GENERATED
    outputs: dict[Path, bytes] = {}

    rep_dir = docs / "results" / "reproduce"
    rep = _read_json(rep_dir / "results.json")
    rep_cmd = command_of(rep, rep_dir, "graspsim reproduce")
    rep_src = "docs/results/reproduce/results.json"
    for name, text in reproduce_pages(rep, rep_cmd, rep_src).items():
        outputs[out_dir / name] = text.encode()
    fig_text, copies = figures_page(rep_dir, rep_cmd, docs / "figures", docs)
    outputs[out_dir / "reproduce_figures.md"] = fig_text.encode()
    outputs.update(copies)

    cc_dir = docs / "results" / "crosscheck"
    cc = _read_json(cc_dir / "results.json")
    outputs[out_dir / "crosscheck.md"] = crosscheck_page(
        cc, command_of(cc, cc_dir, "graspsim crosscheck --json"), "docs/results/crosscheck/results.json").encode()

    bench = _read_json(docs / "bench.json")
    bench_cmd = "graspsim bench --out docs"
    if (docs / "bench.command.txt").is_file():
        bench_cmd = (docs / "bench.command.txt").read_text().strip()
    elif bench and isinstance(bench.get("command_line"), str):
        bench_cmd = bench["command_line"]
    outputs[out_dir / "bench.md"] = bench_page(bench, bench_cmd, "docs/bench.json").encode()
    outputs[out_dir / "protocol_speed.md"] = protocol_speed_page(bench, bench_cmd, "docs/bench.json").encode()

    lb_dir = docs / "results" / "benchmark"
    card = _read_json(lb_dir / "scorecard.json")
    outputs[out_dir / "leaderboard.md"] = leaderboard_page(
        card, command_of(card, lb_dir, "graspsim benchmark"), "docs/results/benchmark/scorecard.json").encode()

    rb_dir = docs / "results" / "robustness"
    rb = _read_json(rb_dir / "results.json")
    outputs[out_dir / "robustness.md"] = robustness_page(
        rb, command_of(rb, rb_dir, "bash scripts/docs_produce.sh robustness"),
        "docs/results/robustness/results.json").encode()
    rt_dir = docs / "results" / "robust-tree"
    rt = _read_json(rt_dir / "results.json")
    outputs[out_dir / "robust_tree.md"] = robustness_page(
        rt, command_of(rt, rt_dir, "bash scripts/docs_produce.sh robust-tree"),
        "docs/results/robust-tree/results.json", about=TREE_RATIO).encode()

    rx_dir = docs / "results" / "relaxation"
    rx = _read_json(rx_dir / "results.json")
    outputs[out_dir / "relaxation.md"] = robustness_page(
        rx, command_of(rx, rx_dir, "bash scripts/docs_produce.sh relaxation"),
        "docs/results/relaxation/results.json", about=MEMORY_RATIO).encode()

    hz_dir = docs / "results" / "horizon"
    hz = _read_json(hz_dir / "results.json")
    outputs[out_dir / "horizon.md"] = twins_page(
        hz, _csv_rows(hz_dir / "results.csv"), command_of(hz, hz_dir, "bash scripts/docs_produce.sh horizon"),
        "docs/results/horizon/results.json").encode()

    ln_dir = docs / "results" / "learning"
    ln_cmd = (ln_dir / "command.txt").read_text().strip() if (ln_dir / "command.txt").is_file() else \
        "bash scripts/docs_produce.sh learning"
    outputs[out_dir / "learning.md"] = learning_page(ln_dir, ln_cmd, "docs/results/learning/").encode()

    cal_dir = docs / "results" / "calibration"
    studies = [(f.name, _read_json(f)) for f in sorted(cal_dir.glob("walk-*.json"),
                                                         key=lambda f: float(f.stem.split("-", 1)[1]))]
    from graspsim.controllers.estimation.joint_ekf import JointEKFSettings

    outputs[out_dir / "calibration.md"] = calibration_page(
        studies, command_of(None, cal_dir, "bash scripts/docs_produce.sh calibration"),
        "docs/results/calibration/walk-*.json", JointEKFSettings().walk_std).encode()

    outputs[out_dir / "parameters.md"] = parameters_page().encode()
    outputs[out_dir / "controllers.md"] = controllers_page().encode()
    outputs.update(api.pages(docs / "reference" / "api"))

    if readme is not None and Path(readme).is_file():
        outputs[Path(readme)] = fill_readme(Path(readme).read_text(), readme_block(rep, rep_cmd)).encode()
    return outputs


def fill_readme(text: str, block: str) -> str:
    """``text`` with the part between the markers replaced by ``block`` (unchanged without markers)."""
    if README_START not in text or README_END not in text:
        return text
    head, rest = text.split(README_START, 1)
    _, tail = rest.split(README_END, 1)
    return f"{head}{README_START}\n{block}{README_END}{tail}"


def write(outputs: Mapping[Path, bytes]) -> list[Path]:
    """Write the outputs that differ from the disk; returns those written."""
    written = []
    for path, content in outputs.items():
        if not path.is_file() or path.read_bytes() != content:
            path.parent.mkdir(parents=True, exist_ok=True)
            path.write_bytes(content)
            written.append(path)
    return written


def check(outputs: Mapping[Path, bytes]) -> list[Path]:
    """The outputs whose file on disk differs from what the results files render (empty: up to date)."""
    return [p for p, content in outputs.items() if not p.is_file() or p.read_bytes() != content]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="docs_results", allow_abbrev=False,
        description="Render the docs' results pages and the README's table from the committed results files.",
        epilog="example: python scripts/docs_results.py --check")
    parser.add_argument("--docs", type=Path, default=Path("docs"), help="the docs folder (default docs)")
    parser.add_argument("--readme", type=Path, default=Path("README.md"), help="the README to fill (default README.md)")
    parser.add_argument("--check", action="store_true",
                        help="write nothing; exit 1 naming every output that differs from its results file")
    args = parser.parse_args(argv)
    outputs = generate(args.docs, args.readme)
    if args.check:
        stale = check(outputs)
        for p in stale:
            print(f"docs_results: stale: {p} (run python scripts/docs_results.py)")
        return 1 if stale else 0
    for p in write(outputs):
        print(f"docs_results: wrote {p}")
    return 0


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
