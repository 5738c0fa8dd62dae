"""The plant's and the controllers' tissue laws from the command line and ``[plant.tissue]``,
``[model.tissue]`` of ``--config``."""

from __future__ import annotations

import argparse
import math
from dataclasses import replace

from graspsim import tissues as tissue_models
from graspsim.commands.config_file import MODEL_TABLE, PLANT_TABLE, load_config
from graspsim.errors import ConfigError
from graspsim.params import TissueParams

MODEL_FIELDS = ("mass", "damping", "alpha", "beta")
"""Parameters of the controllers' (exponential) model; its peak force is the actuator's, the plant's."""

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
