"""Controller options: derived from the constructors, set from the CLI and TOML, recorded, keyed, compared."""

from __future__ import annotations

import dataclasses
import inspect
import json
import subprocess
import sys
import typing
from dataclasses import dataclass

import pytest

from graspsim.cli import main
from graspsim.controllers import available, make
from graspsim.controllers.core.base import controller_class
from graspsim.controllers.core.options import controller_options, options_of, parse
from graspsim.controllers.estimation.state_ekf import EKFSettings
from graspsim.errors import ConfigError
from graspsim.experiments.store import ResultStore
from graspsim.experiments.sweep import (
    ControllerSpec,
    SweepPlan,
    execute,
    parse_controllers,
    parse_spec,
    split_specs,
    table,
)
from graspsim.presets import Conventions, Scenario
from graspsim.reference import ReferenceSpec
from graspsim.runner import run

# a 2-s grasp at 1 ms (2,000 samples): every run here takes milliseconds (MPC: about a second)
SHORT_ARGS = ["--preset", "coarse", "--hold-start", "0.5", "--hold-end", "1", "--ramp-down-end", "1.5",
              "--corner-width", "0.1", "--t-final", "2"]
SHORT = Scenario(
    reference_spec=ReferenceSpec(hold_start=0.5, hold_end=1.0, ramp_down_end=1.5, corner_width=0.1, t_final=2.0),
    conventions=Conventions(sample_period=1e-3),
)


def _cli(argv, cwd=None):
    return subprocess.run([sys.executable, "-m", "graspsim", *argv], capture_output=True, text=True, cwd=cwd)


def _run_json(capsys, argv) -> dict:
    assert main(["run", "--json", *SHORT_ARGS, *argv]) == 0
    return json.loads(capsys.readouterr().out)


# -- the schema comes from the constructors ---------------------------------------------


@pytest.mark.parametrize("name", available())
def test_every_constructor_keyword_is_reachable(name):
    """Each keyword of __init__ is an option, or (a dataclass) each of its fields is, flat or dotted."""
    cls = controller_class(name)
    opts = controller_options(name)
    hints = typing.get_type_hints(cls.__init__)
    for pname, p in inspect.signature(cls.__init__).parameters.items():
        if pname == "self":
            continue
        tp = hints[pname]
        inner = next((a for a in typing.get_args(tp) if a is not type(None)), tp)
        if isinstance(inner, type) and dataclasses.is_dataclass(inner):
            for f in dataclasses.fields(inner):
                assert f"{pname}.{f.name}" in opts or f.name in opts, (name, pname, f.name)
        else:
            assert pname in opts, (name, pname)


@dataclass(frozen=True)
class _Inner:
    gain: float = 2.0
    steps: int = 3


class _Toy:
    name = "toy"

    def __init__(self, *, horizon: float = 1.0, limit: float | None = None, inner: _Inner = _Inner(),
                 pair: tuple[float, float] = (0.0, 1.0), fast: bool = False) -> None:
        pass


def test_a_new_constructor_parameter_is_an_option_at_once():
    opts = options_of(_Toy)
    assert list(opts) == ["horizon", "limit", "inner.gain", "inner.steps", "pair", "fast"]
    assert opts["inner.steps"].default == 3 and opts["limit"].default is None
    assert opts["pair"].coerce("[1, 2.5]", text=True) == (1.0, 2.5)
    assert opts["limit"].coerce("none", text=True) is None and opts["fast"].coerce("yes", text=True) is True
    with pytest.raises(ValueError):
        opts["inner.steps"].coerce("2.5", text=True)


def test_nested_and_flat_options_reach_the_controller():
    m = make("mpc", **parse("mpc", {"ekf.position_std": "2e-4", "control_interval": "0.02",
                                    "applied_horizon": "0.04", "terminal_weights": "1,0.5",
                                    "input_limit": "none"}, where="--set", text=True))
    assert m.ekf == dataclasses.replace(EKFSettings(), position_std=2e-4)
    assert m.transcription.control_interval == 0.02 and m.applied_horizon == 0.04
    assert m.terminal_weights == (1.0, 0.5) and m.input_limit is None
    p = make("pid", **parse("pid", {"kp": "500", "filter_ratio": "5", "anti_windup": "false"},
                            where="--set", text=True))
    assert (p.gains.kp, p.options.filter_ratio, p.options.anti_windup) == (500.0, 5.0, False)
    assert p.gains.ki == 3100.0  # untouched options keep the paper's values


@pytest.mark.parametrize(
    "name, raw, needle",
    [
        ("mpc", {"horizon": "1"}, "allowed: prediction_horizon, applied_horizon"),  # unknown
        ("mpc", {"applied_horizon": "fast"}, "allowed: a finite number"),  # wrong type
        ("mpc", {"applied_horizon": "2"}, "allowed: at most prediction_horizon"),  # out of range
        ("mpc", {"applied_horizon": "0.015"}, "whole multiple of control_interval"),
        ("mpc", {"ekf.input_std": "-1"}, ">= 0"),
        ("mpc", {"degree": "2.5"}, "allowed: an integer"),
        ("mpc", {"estimator": "oracle"}, "measurement, ekf"),
        ("pid", {"kp": "-5"}, ">= 0"),
        ("pid", {"anti_windup": "maybe"}, "true or false"),
        ("fldb", {"settling_time": "0"}, "> 0"),
        ("mpc", {"terminal_weights": "1"}, "2 comma-separated values"),
    ],
)
def test_bad_options_name_the_option_the_value_and_what_is_allowed(name, raw, needle):
    key, value = next(iter(raw.items()))
    with pytest.raises(ConfigError) as exc:
        parse(name, raw, where="--set", text=True)
    msg = str(exc.value)
    assert msg.startswith(f"--set: {name} option") and key in msg and value in msg and needle in msg, msg


# -- graspsim run -------------------------------------------------------------------------


def test_run_records_the_option_in_its_json(capsys, tmp_path):
    """Done-when: ``graspsim run --controller mpc --set applied_horizon=0.01 --json`` records the option."""
    out = tmp_path / "run"
    rec = _run_json(capsys, ["--controller", "mpc", "--set", "applied_horizon=0.01", "--out", str(out)])
    assert rec["controller"] == "mpc" and rec["options"] == {"applied_horizon": 0.01}
    cfg = json.loads((out / "config.json").read_text())
    assert cfg["controller_spec"]["options"] == {"applied_horizon": 0.01}
    assert cfg["controller"]["applied_horizon"] == 0.01  # what the controller itself reports
    assert cfg["controller"]["n_solves"] == 200  # 2 s / 10 ms: it re-planned every 10 ms
    assert cfg["result"]["options"] == {"applied_horizon": 0.01}


def test_an_option_changes_the_run_as_the_python_call_does(capsys):
    default = _run_json(capsys, ["--controller", "pid", "--input-noise", "2", "--seed", "1"])["J"]
    cli = _run_json(capsys, ["--controller", "pid", "--input-noise", "2", "--seed", "1", "--set", "kp=400",
                             "--set", "derivative=velocity"])["J"]
    py = run(make("pid", kp=400.0, derivative="velocity"), SHORT.with_noise(2.0, 0.0, 1)).cost.total
    assert cli == py  # same configuration, same code: equal, not close
    assert cli != default


def test_a_nested_option_changes_the_run_as_the_python_call_does(capsys):
    argv = ["--controller", "mpc", "--output-noise", "5", "--set", "applied_horizon=0.5",
            "--set", "ekf.position_std=1e-5"]
    cli = _run_json(capsys, argv)
    assert cli["options"] == {"applied_horizon": 0.5, "ekf.position_std": 1e-5}
    ctrl = make("mpc", applied_horizon=0.5, ekf=EKFSettings(position_std=1e-5))
    py = run(ctrl, SHORT.with_noise(0.0, 5.0, 0)).cost.total
    assert cli["J"] == py
    default = _run_json(capsys, ["--controller", "mpc", "--output-noise", "5", "--set", "applied_horizon=0.5"])["J"]
    assert default != cli["J"]  # the filter assumed another noise level


def test_variant_syntax_of_run_equals_set(capsys):
    a = _run_json(capsys, ["--controller", "fldb@settling_time=0.2"])
    b = _run_json(capsys, ["--controller", "fldb", "--set", "settling_time=0.2"])
    assert a["J"] == b["J"] and a["options"] == b["options"] == {"settling_time": 0.2}
    assert a["label"] == "fldb@settling_time=0.2" and b["label"] == "fldb"


@pytest.mark.parametrize(
    "extra, needle",
    [
        (["--set", "horizon=1"], "allowed: prediction_horizon"),
        (["--set", "applied_horizon=soon"], "applied_horizon: got 'soon'; allowed: a finite number"),
        (["--set", "applied_horizon=3"], "applied_horizon: got 3.0; allowed: at most prediction_horizon"),
        (["--set", "applied_horizon"], "allowed: KEY=VALUE"),
        (["--set", "control_interval=0.0015", "--set", "applied_horizon=0.0015", "--set", "prediction_horizon=0.003"],
         "whole multiple of the sample period"),  # fits the constructor, not the scenario
    ],
)
def test_bad_option_on_the_cli_exits_2_writing_nothing(extra, needle, tmp_path):
    out = tmp_path / "o"
    proc = _cli(["run", "--controller", "mpc", *SHORT_ARGS, "--out", str(out), *extra], cwd=tmp_path)
    assert proc.returncode == 2, proc.stderr
    lines = [ln for ln in proc.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and needle in lines[0] and "Traceback" not in proc.stderr, proc.stderr
    assert proc.stdout == "" and not out.exists()


def test_list_options_shows_defaults_and_types(capsys):
    assert main(["run", "--controller", "mpc", "--list-options"]) == 0
    text = capsys.readouterr().out
    assert "applied_horizon = 1.0  (a finite number)" in text and "ekf.position_std = none" in text


# -- TOML ---------------------------------------------------------------------------------


def test_toml_controller_table_equals_set(capsys, tmp_path):
    cfg = tmp_path / "c.toml"
    cfg.write_text("[controller.pid]\nkp = 400\nderivative = \"velocity\"\n[controller.fldb]\nsettling_time = 0.3\n")
    toml = _run_json(capsys, ["--controller", "pid", "--config", str(cfg), "--input-noise", "2"])
    cli = _run_json(capsys, ["--controller", "pid", "--set", "kp=400", "--set", "derivative=velocity",
                             "--input-noise", "2"])
    assert toml["J"] == cli["J"] and toml["options"] == cli["options"] == {"derivative": "velocity", "kp": 400.0}
    over = _run_json(capsys, ["--controller", "pid", "--config", str(cfg), "--set", "kp=300", "--input-noise", "2"])
    assert over["options"]["kp"] == 300.0 and over["J"] != toml["J"]  # --set wins over the file


def test_toml_sub_table_reaches_nested_settings(capsys, tmp_path):
    cfg = tmp_path / "c.toml"
    cfg.write_text("[controller.mpc]\napplied_horizon = 0.5\n[controller.mpc.ekf]\nposition_std = 1e-5\n")
    rec = _run_json(capsys, ["--controller", "mpc", "--config", str(cfg)])
    assert rec["options"] == {"applied_horizon": 0.5, "ekf.position_std": 1e-5}


@pytest.mark.parametrize(
    "text, needle",
    [
        ("[controller.pid]\ngain = 3\n", "--config [controller.pid]: pid option: got 'gain'"),
        ("[controller.pid]\nkp = \"high\"\n", "pid option kp: got 'high'; allowed: a finite number"),
        ("[controller.pid]\nkp = -1.0\n", "pid option kp: got -1.0"),
        ("[controller.nope]\nkp = 1.0\n", "got 'nope'; allowed: one of"),
        ("[controllers.pid]\nkp = 1.0\n", "allowed tables"),
    ],
)
def test_bad_toml_option_exits_2(text, needle, tmp_path):
    cfg = tmp_path / "c.toml"
    cfg.write_text(text)
    proc = _cli(["run", "--controller", "pid", "--config", str(cfg), *SHORT_ARGS], cwd=tmp_path)
    lines = [ln for ln in proc.stderr.splitlines() if ln.strip()]
    assert proc.returncode == 2 and len(lines) == 1 and needle in lines[0], proc.stderr


# -- specs, variants and the store key ------------------------------------------------------


def test_spec_syntax():
    assert split_specs("pid, mpc@terminal_weights=[1,2]@applied_horizon=0.1,fldb") == [
        "pid", "mpc@terminal_weights=[1,2]@applied_horizon=0.1", "fldb"]
    specs = parse_controllers("pid,mpc@applied_horizon=0.1@prediction_horizon=2,mpc@label=fast@applied_horizon=0.1",
                              ())
    assert [s.label for s in specs] == ["pid", "mpc@applied_horizon=0.1@prediction_horizon=2", "fast"]
    assert dict(specs[1].options) == {"applied_horizon": 0.1, "prediction_horizon": 2.0}
    base = parse_controllers("mpc,pid", (), base={"mpc": {"applied_horizon": 0.5}})
    assert dict(base[0].options) == {"applied_horizon": 0.5} and base[1].options == ()
    with pytest.raises(ConfigError, match="mpc option applied_horizon: got 'x'"):
        parse_controllers("pid,mpc@applied_horizon=x", ())
    with pytest.raises(ConfigError, match="NAME@KEY=VALUE"):
        parse_spec("mpc@applied_horizon")


def test_store_key_changes_with_an_option_and_not_with_a_label():
    a, b = ControllerSpec.of("pid"), ControllerSpec.of("pid", kp=500.0)
    c = ControllerSpec.of("pid", label="soft", kp=500.0)
    plan = SweepPlan(controllers=(a, b), scenario=SHORT, cells=((0.0, 0.0),), seeds=(0,))
    plan2 = SweepPlan(controllers=(a, c), scenario=SHORT, cells=((0.0, 0.0),), seeds=(0,))
    assert plan.key(a, (0.0, 0.0), 0) != plan.key(b, (0.0, 0.0), 0)
    assert plan.key(b, (0.0, 0.0), 0) == plan2.key(c, (0.0, 0.0), 0)  # the label is no part of the numbers
    assert b.label == "pid@kp=500.0" and c.label == "soft"
    assert parse_spec("pid@kp=500") .identity() == b.identity()  # CLI text and Python give one key
    with pytest.raises(ConfigError, match="differ in name or options"):
        SweepPlan(controllers=(b, c), scenario=SHORT, cells=((0.0, 0.0),), seeds=(0,))


def test_variants_side_by_side_in_a_sweep(tmp_path):
    specs = parse_controllers("pid,pid@kp=400,pid@label=stiff@kp=1500", ())
    plan = SweepPlan(controllers=specs, scenario=SHORT, cells=((2.0, 0.0),), seeds=(0, 1))
    with ResultStore(tmp_path / "s.sqlite", plan.config()) as st:
        execute(plan, st, progress=False)
        rows = table(plan, st)
    j = {(r["controller"], r["seed"]): r["J_measured"] for r in rows}
    assert set(j) == {(lab, s) for lab in ("pid", "pid@kp=400", "stiff") for s in (0, 1)}
    for s in (0, 1):
        assert j[("pid@kp=400", s)] == run(make("pid", kp=400.0), SHORT.with_noise(2.0, 0.0, s)).costs["measured"].total
        assert len({j[("pid", s)], j[("pid@kp=400", s)], j[("stiff", s)]}) == 3
    assert plan.config()["controllers"][1] == {"name": "pid", "options": {"kp": 400.0}, "label": "pid@kp=400"}


def test_map_shows_variant_labels(tmp_path):
    out = tmp_path / "map"
    proc = _cli(["map", "--controllers", "fldb,fldb@settling_time=0.05", "--input-noise", "0,5", "--output-noise", "0",
                 "--seeds", "1", "--workers", "1", "--no-progress", "--out", str(out), *SHORT_ARGS], cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    rows = (out / "results.csv").read_text().splitlines()
    assert {r.split(",")[0] for r in rows[1:]} == {"fldb", "fldb@settling_time=0.05"}
    res = json.loads((out / "results.json").read_text())
    assert {c["label"]: c["options"] for c in res["config"]["controllers"]} == {
        "fldb": {}, "fldb@settling_time=0.05": {"settling_time": 0.05}}
    assert "fldb@settling_time=0.05" in proc.stdout and (out / "fig6_map_measured.png").stat().st_size > 0


def test_sweep_refuses_an_option_that_does_not_fit_the_scenario_before_any_run(tmp_path):
    out = tmp_path / "map"
    proc = _cli(["map", "--controllers", "pid,olopt@control_interval=0.0015", "--input-noise", "0",
                 "--output-noise", "0", "--seeds", "1", "--out", str(out), *SHORT_ARGS], cwd=tmp_path)
    lines = [ln for ln in proc.stderr.splitlines() if ln.strip()]
    assert proc.returncode == 2 and len(lines) == 1, proc.stderr
    assert "olopt@control_interval=0.0015" in lines[0] and "whole multiple of the sample period" in lines[0]
    assert not out.exists()


def test_reproduce_table_fits_variant_labels():
    from graspsim.experiments import reproduce

    names = ["pid", "pid@label=a-very-long-variant-name"]
    rows = [{"controller": n, "input_noise": c[0], "output_noise": c[1], "seed": 0, "status": "ok",
             "J_measured": 1.0 + i, "J_true": 1.0 + i}
            for i, n in enumerate(names) for c in reproduce.CONDITIONS.values()]
    text = reproduce.format_table(reproduce.summarize(rows, names), names, 1)
    line = next(ln for ln in text.splitlines() if names[1] in ln)
    assert line.split()[:3] == ["none", names[1], "2.000e+00"]


def test_mpc_study_takes_shared_options_and_refuses_the_swept_ones(tmp_path):
    from graspsim.experiments import mpc_study

    specs, pairs = mpc_study.specs((1.0,), (0.1, 1.0), reference=parse_spec("olopt@label=ol"),
                                   options={"estimator": "measurement"})
    assert pairs == [(1.0, 0.1), (1.0, 1.0)] and specs[-1].label == "ol"
    assert all(dict(s.options)["estimator"] == "measurement" for s in specs[:2])
    proc = _cli(["mpc-study", "--set", "prediction_horizon=2", "--out", str(tmp_path / "m")], cwd=tmp_path)
    assert proc.returncode == 2 and "--prediction-horizons" in proc.stderr and "Traceback" not in proc.stderr


def test_mpc_study_records_shared_options_and_the_reference_label(tmp_path):
    out = tmp_path / "m"
    proc = _cli(["mpc-study", "--prediction-horizons", "0.5", "--applied-horizons", "0.5", "--conditions", "none",
                 "--seeds", "1", "--reference", "fldb@label=deadbeat@settling_time=0.2", "--set",
                 "estimator=measurement", "--workers", "1", "--no-progress", "--codegen", "off", "--out", str(out),
                 *SHORT_ARGS],
                cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    res = json.loads((out / "results.json").read_text())
    assert {c["label"]: c["options"] for c in res["config"]["controllers"]} == {
        "mpc_tp0.5_ta0.5": {"applied_horizon": 0.5, "estimator": "measurement", "prediction_horizon": 0.5},
        "deadbeat": {"settling_time": 0.2}}
    ref = res["measured"]["reference"]["none"]["deadbeat"]
    assert ref == run(make("fldb", settling_time=0.2), SHORT).costs["measured"].total
    assert "reference none: deadbeat" in proc.stdout
