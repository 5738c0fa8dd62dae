"""Options shared by several subcommands: scenario, noise, preset, output folder."""

from __future__ import annotations

import argparse
import json
import math
import os
import shutil
import tempfile
import tomllib
from contextlib import contextmanager
from dataclasses import fields, replace
from pathlib import Path

from graspsim import tissues as tissue_models
from graspsim.errors import ConfigError
from graspsim.footprint import check_run_fits
from graspsim.noise import NoiseSpec
from graspsim.params import CostWeights, TissueParams
from graspsim.presets import PRESETS, Scenario, preset
from graspsim.reference import ReferenceSpec


def number(text: str) -> float:
    """argparse type: a finite float."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"got {text!r}; allowed: a number") from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"got {text!r}; allowed: a finite number")
    return value


def percent(text: str) -> float:
    """argparse type: a noise level in percent, in [0, MAX_NOISE_PCT]."""
    from graspsim.noise import MAX_NOISE_PCT, NOISE_RANGE

    value = number(text)
    if not 0 <= value <= MAX_NOISE_PCT:
        raise argparse.ArgumentTypeError(f"got {text!r}; {NOISE_RANGE}")
    return value


def natural(text: str) -> int:
    """argparse type: an integer >= 0."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"got {text!r}; allowed: an integer >= 0") from None
    if value < 0:
        raise argparse.ArgumentTypeError(f"got {text!r}; allowed: an integer >= 0")
    return value


def positive_int(text: str) -> int:
    value = natural(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"got {text!r}; allowed: an integer >= 1")
    return value


def add_scenario_options(p: argparse.ArgumentParser) -> None:
    """--preset, --config, tissue and reference overrides, conventions."""
    g = p.add_argument_group("scenario (defaults: the paper's)")
    g.add_argument("--preset", default="paper", help=f"conventions preset: {', '.join(PRESETS)} (default paper)")
    g.add_argument("--config", type=Path, help="TOML file with [tissue], [plant.tissue], [model.tissue], [reference], "
                   "[conventions], [weights] tables")
    g.add_argument("--tissue", dest="plant_tissue", metavar="NAME",
                   help="the plant's tissue model: " + ", ".join(tissue_models.names()) + " (default exponential; "
                        "its alpha and beta are --alpha and --beta)")
    g.add_argument("--tissue-param", dest="plant_tissue_params", action="append", default=[], metavar="KEY=VALUE",
                   help="a parameter of the plant's tissue model, repeatable: k=400, c=2, n=1.5, lam=0.3, "
                        "g=0.3,0.2, tau=0.5,5 (lists comma-separated)")
    for f in fields(TissueParams):
        g.add_argument(f"--{f.name.replace('_', '-')}", dest=f"tissue:{f.name}", type=number,
                       help=f"tissue {f.name} (default {f.default})")
    m = p.add_argument_group("the controllers' model of the tissue (default: the plant's, i.e. no mismatch)")
    m.add_argument("--model-tissue", dest="model_tissue", metavar="NAME",
                   help="the model's tissue law: " + ", ".join(tissue_models.names()) + " (default exponential; "
                        "its alpha and beta are --model-alpha and --model-beta)")
    m.add_argument("--model-param", dest="model_tissue_params", action="append", default=[], metavar="KEY=VALUE",
                   help="a parameter of the model's tissue law, repeatable, as --tissue-param: k=400, g=0.3,0.2")
    for name in MODEL_FIELDS:
        m.add_argument(f"--model-{name.replace('_', '-')}", dest=f"model:{name}", type=number,
                       help=f"the controllers' {name} (default: the plant's)")
    for f in fields(ReferenceSpec):
        kind = str if isinstance(f.default, str) else number
        g.add_argument(f"--{f.name.replace('_', '-')}", dest=f"reference:{f.name}", type=kind,
                       help=f"reference {f.name} (default {f.default})")
    g.add_argument("--sample-period", dest="conventions:sample_period", type=number, help="control and noise period in s")
    g.add_argument("--physics-step", dest="conventions:physics_step", type=number, help="integration step in s (divides the period)")
    g.add_argument("--cost-state", dest="conventions:cost_state", help="measured | true")
    g.add_argument("--cost-control", dest="conventions:cost_control", help="applied | commanded")
    g.add_argument("--measurement", dest="conventions:measurement", help="position_velocity | position")


def add_noise_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--input-noise", type=percent, default=0.0, help="input noise std in %% of the peak force")
    p.add_argument("--output-noise", type=percent, default=0.0, help="output noise std in %% of the max position")
    p.add_argument("--seed", type=natural, default=0, help="seed of the noise streams (default 0)")


MODEL_FIELDS = ("mass", "damping", "alpha", "beta")
"""Parameters of the controllers' (exponential) model; its peak force is the actuator's, the plant's."""
MODEL_TABLE = "model"
"""The ``--config`` table of the controllers' model: ``[model.tissue]``."""


def check_model_tissue(name: str, field: str = "--model-tissue") -> str:
    """Refuse a model tissue law the controllers cannot believe: a name the laws do not index."""
    from graspsim.tissues import dispatch

    if name in dispatch.INDEXED:
        return name
    raise ConfigError(field, name, "allowed: " + ", ".join(dispatch.INDEXED))


def _model_table(data: dict) -> tuple[dict, str | None, dict]:
    """The ``[model.tissue]`` table of a ``--config`` file, checked: (jaw and alpha/beta values, law, law params).

    ``model = NAME`` (or ``name = NAME``) is the law; mass, damping, alpha, beta the belief's
    jaw and exponential parameters; any other key a parameter of the law (checked later).
    """
    table = data.get(MODEL_TABLE, {})
    if not isinstance(table, dict) or set(table) - {"tissue"}:
        raise ConfigError(f"--config [{MODEL_TABLE}]", sorted(table) if isinstance(table, dict) else table,
                          "allowed: one table [model.tissue]")
    tis = table.get("tissue", {})
    if not isinstance(tis, dict):
        raise ConfigError("--config [model.tissue]", tis, "allowed: a table of the model's parameters")
    out, law, params = {}, None, {}
    for key, value in tis.items():
        if key in ("model", "name"):
            law = check_model_tissue(value, f"--config [model.tissue] {key}")
        elif key in MODEL_FIELDS:
            out[key] = value
        else:
            params[key] = value
    return out, law, params


def model_from(truth: TissueParams, model_kw: dict) -> TissueParams | None:
    """The controllers' model: the truth with ``model_kw`` changed, or None if nothing is changed."""
    if not model_kw:
        return None
    for key, value in model_kw.items():
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) or value <= 0:
            raise ConfigError(f"model.{key}", value, "allowed: a finite number > 0")
    return replace(truth, **{k: float(v) for k, v in model_kw.items()})


def scenario_from_args(args: argparse.Namespace) -> Scenario:
    """The Scenario the options describe: preset, then TOML config, then flags.

    The plant's tissue (the truth) comes from ``[tissue]`` and ``--alpha``...; the controllers'
    model (the belief) from ``[model.tissue]`` and ``--model-alpha``..., each unset parameter
    equal to the truth's (no model option: no mismatch).
    """
    conv = preset(args.preset)
    tissue_kw: dict = {}
    model_kw: dict = {}
    ref_kw: dict = {}
    conv_kw: dict = {}
    weight_kw: dict = {}
    model_law, model_params, model_where = None, {}, "--model-param"
    if getattr(args, "model_tissue", None) is not None:
        check_model_tissue(args.model_tissue)
    if getattr(args, "config", None) is not None:
        data = load_config(args.config)
        known = {"tissue": TissueParams, "reference": ReferenceSpec, "conventions": type(conv), "weights": CostWeights}
        jaw_kw, model_law, model_params = _model_table(data)
        model_kw.update(jaw_kw)
        if model_law is not None or model_params:
            model_where = "--config [model.tissue]"
        for table, value in data.items():
            if table in (CONTROLLER_TABLE, MODEL_TABLE, PLANT_TABLE):
                continue  # read by controller_tables(), _model_table() and plant_tissue_from()
            if table not in known or not isinstance(value, dict):
                raise ConfigError("--config", table, "allowed tables: " + ", ".join([*known, "plant.tissue", "model.tissue", CONTROLLER_TABLE]))
            names = {f.name for f in fields(known[table])}
            for key in value:
                if key not in names:
                    raise ConfigError(f"--config [{table}]", key, "allowed keys: " + ", ".join(sorted(names)))
        tissue_kw.update(data.get("tissue", {}))
        ref_kw.update(data.get("reference", {}))
        conv_kw.update(data.get("conventions", {}))
        weight_kw.update(data.get("weights", {}))
    for key, value in vars(args).items():
        if value is None:
            continue
        group, _, name = key.partition(":")
        target = {"tissue": tissue_kw, "model": model_kw, "reference": ref_kw, "conventions": conv_kw}.get(group)
        if name and target is not None:
            target[name] = value
    noise = NoiseSpec(getattr(args, "input_noise", 0.0), getattr(args, "output_noise", 0.0))
    truth = TissueParams(**tissue_kw)
    model = model_from(truth, model_kw)
    scenario = Scenario(
        tissue=truth,
        model=model,
        plant_tissue=plant_tissue_from(args, truth),
        model_tissue=model_tissue_from(args, truth if model is None else model, model_law, model_params, model_where),
        weights=CostWeights(**weight_kw),
        reference_spec=ReferenceSpec(**ref_kw),
        conventions=replace(conv, **conv_kw),
        noise=noise,
        seed=getattr(args, "seed", 0),
    )
    check_run_fits(scenario)  # refused before any work, with the size the run would need
    return scenario


PLANT_TABLE = "plant"
"""The ``--config`` table of the plant: ``[plant.tissue]`` with ``model = NAME`` and its parameters."""


def _tissue_value(item: str, text: str, flag: str = "--tissue-param"):
    """A ``--tissue-param`` value: a number, or comma-separated numbers (a list)."""
    parts = [t.strip() for t in text.split(",")]
    try:
        values = [float(t) for t in parts]
    except ValueError:
        raise ConfigError(flag, item, "allowed: KEY=NUMBER or KEY=N1,N2,... (e.g. tau=0.5,5)") from None
    return values[0] if len(values) == 1 else tuple(values)


def plant_tissue_from(args: argparse.Namespace, jaw: TissueParams):
    """The plant's tissue record of ``--tissue``/``--tissue-param`` over ``[plant.tissue]``; None: exponential.

    alpha and beta of a model that has them are the scenario's (``--alpha``, ``--beta``,
    ``[tissue]``), so the reference, the noise scales and the plant use one number: giving
    them as tissue parameters is refused.
    """
    name, params, where = None, {}, "--tissue-param"
    if getattr(args, "config", None) is not None:
        plant = load_config(args.config).get(PLANT_TABLE)
        if plant is not None:
            if not isinstance(plant, dict) or set(plant) - {"tissue"} or not isinstance(plant.get("tissue", {}), dict):
                raise ConfigError(f"--config [{PLANT_TABLE}]", plant, "allowed: one table [plant.tissue]")
            table = dict(plant.get("tissue", {}))
            name = table.pop("model", None)
            params, where = table, f"--config [{PLANT_TABLE}.tissue]"
    return _tissue_record(args, jaw, name, params, where, dest="plant_tissue", flag="--tissue-param",
                          jaw_flags="--alpha, --beta", check_name=lambda n: n)


def model_tissue_from(args: argparse.Namespace, belief: TissueParams, name: str | None = None,
                      params: dict | None = None, where: str = "--model-param"):
    """The belief's tissue record of ``--model-tissue``/``--model-param`` over ``[model.tissue]``; None: exponential.

    Mirrors :func:`plant_tissue_from`: alpha and beta of a model that has them are the belief's
    (``--model-alpha``, ``--model-beta``, else the plant's), so giving them as parameters is refused.
    """
    try:
        return _tissue_record(args, belief, name, dict(params or {}), where, dest="model_tissue",
                              flag="--model-param", jaw_flags="--model-alpha, --model-beta",
                              check_name=check_model_tissue)
    except ConfigError as exc:  # name the belief's parameter, not the plant's
        if not exc.field.startswith("tissue."):
            raise
        raise ConfigError(exc.field.replace("tissue.", "model.tissue.", 1), exc.value, exc.allowed) from None


def _tissue_record(args: argparse.Namespace, jaw: TissueParams, name: str | None, params: dict, where: str, *,
                   dest: str, flag: str, jaw_flags: str, check_name):
    """The record of model ``args.<dest>`` (over the file's ``name``) with ``args.<dest>_params`` (``flag``
    KEY=VALUE) over the file's ``params``; alpha and beta of a model that has them are ``jaw``'s (set by
    ``jaw_flags``), so giving them as parameters is refused. None when neither a model nor a parameter is given."""
    given = getattr(args, dest, None)
    if given is not None:
        if name is not None and given != name:
            params, where = {}, flag  # another model than the file's: its parameters do not apply
        name = given
    for item in getattr(args, f"{dest}_params", None) or []:
        key, eq, text = item.partition("=")
        if not eq or not key.strip():
            raise ConfigError(flag, item, "allowed: KEY=VALUE, e.g. tau=0.5,5")
        params[key.strip()] = _tissue_value(item, text, flag)
        where = flag
    if name is None and not params:
        return None
    model = tissue_models.get(tissue_models.DEFAULT if name is None else check_name(name))
    allowed = [k for k in model.parameter_names() if k not in ("alpha", "beta")]
    for key in params:
        if key in ("alpha", "beta") and key in model.parameter_names():
            raise ConfigError(where, key, f"allowed: {', '.join(allowed) or 'none'} (alpha and beta are {jaw_flags})")
        if key not in model.parameter_names():
            raise ConfigError(where, key, f"allowed: a parameter of {model.name}: {', '.join(allowed) or 'none'}")
    shared = {k: getattr(jaw, k) for k in ("alpha", "beta") if k in model.parameter_names()}
    return model.make(**shared, **params)


CONTROLLER_TABLE = "controller"
"""The ``--config`` table of controller options: ``[controller.mpc]``, ``[controller.mpc.ekf]``..."""


def load_config(path: Path) -> dict:
    """The ``--config`` TOML file as a dict, or ConfigError naming the file."""
    try:
        return tomllib.loads(Path(path).read_text())
    except OSError as exc:
        raise ConfigError("--config", str(path), f"allowed: a readable TOML file ({exc.strerror})") from None
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise ConfigError("--config", str(path), f"allowed: valid TOML ({exc})") from None


def controller_tables(args: argparse.Namespace) -> dict[str, dict]:
    """The validated options of each ``[controller.NAME]`` table of ``--config`` (typed, dotted names)."""
    if getattr(args, "config", None) is None:
        return {}
    from graspsim.controllers import available
    from graspsim.controllers.options import flatten, parse

    data = load_config(args.config).get(CONTROLLER_TABLE, {})
    if not isinstance(data, dict):
        raise ConfigError(f"--config [{CONTROLLER_TABLE}]", data, "allowed: tables [controller.NAME] of options")
    out = {}
    for name, table in data.items():
        if name not in available():
            raise ConfigError(f"--config [{CONTROLLER_TABLE}.NAME]", name, "allowed: one of " + ", ".join(available()))
        if not isinstance(table, dict):
            raise ConfigError(f"--config [{CONTROLLER_TABLE}]", name, "allowed: a table [controller.NAME] of options")
        out[name] = parse(name, flatten(table), where=f"--config [{CONTROLLER_TABLE}.{name}]", text=False)
    return out


def add_set_option(p: argparse.ArgumentParser, what: str = "the chosen controller") -> None:
    """--set KEY=VALUE (repeatable) and --list-options."""
    p.add_argument("--set", dest="set_options", action="append", default=[], metavar="KEY=VALUE",
                   help=f"an option of {what}, repeatable: applied_horizon=0.01, kp=700, ekf.position_std=1e-4, "
                        "input_limit=none, terminal_weights=1,0.1 (--list-options shows them)")
    p.add_argument("--list-options", action="store_true", help="list the options of the controller and exit")


def set_options(args: argparse.Namespace) -> dict[str, str]:
    """``--set KEY=VALUE`` pairs as {KEY: VALUE text}; a pair without ``=`` is refused."""
    out: dict[str, str] = {}
    for item in getattr(args, "set_options", None) or []:
        key, eq, value = item.partition("=")
        if not eq or not key.strip():
            raise ConfigError("--set", item, "allowed: KEY=VALUE, e.g. applied_horizon=0.01")
        out[key.strip()] = value
    return out


def print_options(name: str) -> None:
    """The options of controller ``name``, one a line (``--list-options``)."""
    from graspsim.controllers.options import describe

    lines = describe(name)
    print(f"options of {name} (--set KEY=VALUE, [controller.{name}] in --config):")
    print("\n".join("  " + ln for ln in lines) if lines else "  (none)")


def check_output_dir(path: Path) -> Path:
    """Refuse an output folder that cannot be created or written."""
    path = Path(path)
    parent = path if path.exists() else path.parent
    while not parent.exists() and parent != parent.parent:
        parent = parent.parent
    if path.exists() and not path.is_dir():
        raise ConfigError("--out", str(path), "allowed: a folder (this is a file)")
    try:  # the only reliable test (root passes os.access everywhere): make and remove a folder
        probe = tempfile.mkdtemp(prefix=".graspsim-probe.", dir=parent)
        os.rmdir(probe)
    except OSError as exc:
        raise ConfigError("--out", str(path), f"allowed: a folder that can be written ({exc.strerror})") from None
    return path


@contextmanager
def atomic_dir(path: Path):
    """Yield a temporary folder beside ``path``; move its files into ``path`` only on success."""
    path = check_output_dir(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{path.name}.", dir=path.parent))
    try:
        yield tmp
        path.mkdir(parents=True, exist_ok=True)
        for item in tmp.iterdir():
            os.replace(item, path / item.name)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def print_json_result(result, out: Path | None) -> None:
    """Print ``result`` as JSON and, if ``out`` is given, write the same text there atomically."""
    text = json.dumps(result, indent=2, default=_jsonable)
    print(text)
    if out is not None:
        out = Path(out)
        out.parent.mkdir(parents=True, exist_ok=True)
        tmp = out.with_suffix(out.suffix + ".tmp")
        tmp.write_text(text + "\n")
        tmp.replace(out)


def check_output_file(path: Path | None) -> None:
    """Refuse, before any work, an output file whose folder cannot be made or written."""
    if path is not None:
        path = Path(path)
        if path.is_dir():
            raise ConfigError("--out", str(path), "allowed: a file name (this is a folder)")
        check_output_dir(path.parent)


def write_json(path: Path, obj) -> None:
    Path(path).write_text(json.dumps(obj, indent=2, sort_keys=True, default=_jsonable) + "\n")


def _jsonable(obj):
    import numpy as np

    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, Path):
        return str(obj)
    raise TypeError(f"not JSON-serialisable: {type(obj).__name__}")
