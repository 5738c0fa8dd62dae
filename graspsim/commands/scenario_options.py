"""The scenario on the command line: preset, ``--config``, tissue and reference overrides, noise."""

from __future__ import annotations

import argparse
from dataclasses import fields, replace
from pathlib import Path

from graspsim import tissues as tissue_models
from graspsim.commands.argtypes import natural, number
from graspsim.commands.config_file import CONTROLLER_TABLE, MODEL_TABLE, PLANT_TABLE, load_config
from graspsim.commands.tissue_options import (
    MODEL_FIELDS,
    _model_table,
    check_model_tissue,
    model_from,
    model_tissue_from,
    plant_tissue_from,
)
from graspsim.errors import ConfigError
from graspsim.footprint import check_run_fits
from graspsim.noise import NoiseSpec
from graspsim.params import CostWeights, TissueParams
from graspsim.presets import PRESETS, Scenario, preset
from graspsim.reference import ReferenceSpec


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
    g.add_argument("--sample-period", dest="conventions:sample_period", type=number,
                   help="control and noise period in s")
    g.add_argument("--physics-step", dest="conventions:physics_step", type=number,
                   help="integration step in s (divides the period)")
    g.add_argument("--cost-state", dest="conventions:cost_state", help="measured | true")
    g.add_argument("--cost-control", dest="conventions:cost_control", help="applied | commanded")
    g.add_argument("--measurement", dest="conventions:measurement", help="position_velocity | position")

def add_noise_options(p: argparse.ArgumentParser, *, default: float = 0.0) -> None:
    """--input-noise, --output-noise (one level each: a command that runs one condition) and --seed."""
    from graspsim.commands.argtypes import one_value
    from graspsim.experiments.grammar import NOISE_LEVELS

    level = one_value(NOISE_LEVELS)
    p.add_argument("--input-noise", type=level, default=default, metavar="LEVEL",
                   help=f"input noise std in %% of the peak force, one level (default {default:g})")
    p.add_argument("--output-noise", type=level, default=default, metavar="LEVEL",
                   help=f"output noise std in %% of the max position, one level (default {default:g})")
    p.add_argument("--seed", type=natural, default=0, help="seed of the noise streams (default 0)")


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
                raise ConfigError("--config", table,
                                  "allowed tables: "
                                  + ", ".join([*known, "plant.tissue", "model.tissue", CONTROLLER_TABLE]))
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
