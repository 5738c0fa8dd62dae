"""The command line: results on stdout, bad input as one line and exit code 2, nothing half-written."""

import json
import subprocess
import sys

import pytest

from graspsim.cli import main


def test_run_json_prints_a_cost(capsys):
    assert main(["run", "--controller", "feedforward", "--backend", "mujoco", "--json",
                 "--hold-start", "0.5", "--hold-end", "1", "--ramp-down-end", "1.5",
                 "--corner-width", "0.1", "--t-final", "2"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["controller"] == "feedforward" and out["backend"] == "mujoco"
    assert out["J"] > 0 and set(out["cost"]) == {"total", "position", "velocity", "control"}
    assert out["conventions"]["sample_period"] == 1e-4 and set(out["costs"]) == {"measured", "true"}


def test_run_at_model_truth_runs_the_twin_on_the_truth(capsys):
    """``NAME@model=truth`` is the known-model twin on the truth's model, as in the sweeps: with a
    wrong belief given, the same J as with the right one (exactly: the same scenario then)."""
    short = ["--hold-start", "0.5", "--hold-end", "1", "--ramp-down-end", "1.5", "--corner-width", "0.1",
             "--t-final", "2", "--json"]

    def cost(controller, *extra):
        assert main(["run", "--controller", controller, *short, *extra]) == 0
        return json.loads(capsys.readouterr().out)["J"]

    right = cost("fldb-adaptive@model=truth")
    assert cost("fldb-adaptive@model=truth", "--model-alpha", "50") == right
    # the belief matters to the twin when it is not told the truth, so the check above can fail
    assert cost("fldb-adaptive@ekf.learn=false", "--model-alpha", "50") != right


def test_run_writes_trajectory_and_config(tmp_path):
    out = tmp_path / "run"
    assert main(
        ["run", "--input-noise", "1", "--output-noise", "1", "--seed", "3", "--t-final", "12", "--out", str(out)]
    ) == 0
    lines = (out / "trajectory.csv").read_text().splitlines()
    assert lines[0] == "t,x1,x2,x1_ref,x2_ref,y,u_cmd,u_applied" and len(lines) == 120_001
    cfg = json.loads((out / "config.json").read_text())
    assert cfg["scenario"]["seed"] == 3 and cfg["result"]["input_noise"] == 1.0
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]  # no temporary left


def test_corner_shape_is_a_choice(capsys):
    base = ["run", "--json", "--t-final", "12"]
    assert main(base + ["--corner-shape", "parabolic"]) == 0
    parabolic = json.loads(capsys.readouterr().out)["J"]
    assert main(base) == 0
    cosine = json.loads(capsys.readouterr().out)["J"]
    assert parabolic < cosine  # constant-acceleration blends need less force (pi^2/8 less)
    assert main(base + ["--corner-shape", "square"]) == 2


def test_toml_config_sets_the_tissue(tmp_path, capsys):
    from graspsim.controllers import make
    from graspsim.params import TissueParams
    from graspsim.presets import Scenario
    from graspsim.reference import ReferenceSpec
    from graspsim.runner import run

    cfg = tmp_path / "c.toml"
    cfg.write_text("[tissue]\nalpha = 30.0\n[reference]\nt_final = 12.0\n")
    assert main(["run", "--controller", "pid", "--config", str(cfg), "--json"]) == 0
    toml = json.loads(capsys.readouterr().out)["J"]
    # the same tissue and reference set from Python: equal, exactly (same configuration, same code)
    stiff = Scenario(tissue=TissueParams(alpha=30.0), reference_spec=ReferenceSpec(t_final=12.0))
    assert toml == run(make("pid"), stiff).cost.total
    # and the tissue did change the run (the liver's alpha is 25 N)
    liver = Scenario(reference_spec=ReferenceSpec(t_final=12.0))
    assert toml != run(make("pid"), liver).cost.total


@pytest.mark.parametrize(
    "argv, needle",
    [
        (["run", "--input-noise", "-1"], "--input-noise"),
        (["run", "--output-noise", "abc"], "--output-noise"),
        (["run", "--controller", "nope"], "--controller"),
        (["run", "--backend", "bullet"], "--backend"),
        (["run", "--sample-period", "0"], "sample_period"),
        (["run", "--sample-period", "3e-4"], "sample_period"),
        (["run", "--mass", "-2"], "tissue.mass"),
        (["run", "--seed", "x"], "--seed"),
        (["run", "--backend", "mujoco", "--mjcf", "/nonexistent/g.xml"], "mjcf"),
        (["run", "--out", "/proc/forbidden/x"], "--out"),
        (["run", "--preset", "fancy"], "preset"),
        (["run", "--cost-state", "both"], "cost_state"),
        (["run", "--config", "/tmp"], "--config"),
        (["tune-pid", "--out", "/proc/forbidden/r.json"], "--out"),
    ],
)
def test_bad_input_is_one_line_and_exit_2(argv, needle, tmp_path):
    proc = subprocess.run([sys.executable, "-m", "graspsim", *argv], capture_output=True, text=True, cwd=tmp_path)
    assert proc.returncode == 2, proc.stderr
    lines = [ln for ln in proc.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and needle in lines[0] and "Traceback" not in proc.stderr
    assert proc.stdout == ""


def test_malformed_mjcf_is_refused(tmp_path):
    bad = tmp_path / "bad.xml"
    bad.write_text("<mujoco><worldbody>")
    out = tmp_path / "o"
    proc = subprocess.run([sys.executable, "-m", "graspsim", "run", "--backend", "mujoco", "--mjcf", str(bad),
                           "--out", str(out)], capture_output=True, text=True)
    assert proc.returncode == 2 and "mjcf" in proc.stderr and "Traceback" not in proc.stderr
    assert not out.exists()


def test_crosscheck_reports_agreement(capsys):
    assert main(["crosscheck", "--controllers", "feedforward", "--t-final", "12", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    row = out["rows"][0]
    assert row["ok"] and row["position"] < 1e-9


def test_tune_pid_reports_pso_beside_grid(capsys):
    assert main(["tune-pid", "--particles", "3", "--iterations", "1", "--points", "2",
                 "--tune-sample-period", "1e-3", "--threads", "1"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["pso"]["n_evaluations"] == 6 and out["grid"]["n_evaluations"] == 8
    assert out["pso"]["J"] > 0 and out["grid"]["J"] > 0


def test_tune_pid_refuses_an_empty_box():
    proc = subprocess.run(
        [sys.executable, "-m", "graspsim", "tune-pid", "--kp", "5", "1"], capture_output=True, text=True
    )
    assert proc.returncode == 2 and "--kp" in proc.stderr and "Traceback" not in proc.stderr


# -- the parser: whole option names, a description and a working example per command ---------------


def _subparsers():
    import argparse

    from graspsim.cli import build_parser

    parser = build_parser()
    (action,) = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
    names = {}
    for name, sub in action.choices.items():  # an alias maps to the same parser: keep its first name
        names.setdefault(id(sub), (name, sub))
    return parser, dict(names.values())


@pytest.mark.parametrize("argv, needle", [
    (["run", "--input-nois", "5"], "--input-nois"),  # an abbreviation of --input-noise
    (["identify", "--see", "7"], "--see"),  # of --seed or --seeds
    (["map", "--controller", "pid"], "--controller"),  # of --controllers
    (["mismatch", "--alpha-sc", "1:3:9"], "--alpha-sc"),  # of --alpha-scale
    (["--vers", "run"], "--vers"),  # of the top parser's --version
])
def test_abbreviations_are_refused(argv, needle, capsys):
    from graspsim.cli import build_parser

    with pytest.raises(SystemExit) as exc:
        build_parser().parse_args(argv)
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert err.startswith("graspsim: error: unrecognized arguments: ") and needle in err


def test_abbreviations_exit_2_from_the_command_line(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "graspsim", "run", "--input-nois", "5"], capture_output=True,
                          text=True, cwd=tmp_path, timeout=300)
    assert proc.returncode == 2 and "unrecognized arguments: --input-nois 5" in proc.stderr
    assert proc.stdout == ""


def test_seed_is_the_first_seed_and_seeds_the_count_everywhere():
    from graspsim.cli import build_parser

    parser = build_parser()
    ident = parser.parse_args(["identify", "--seed", "7"])
    assert (ident.seed, ident.seeds) == (7, 3)
    for cmd in ("map", "mismatch", "mpc-study", "reproduce"):
        a = parser.parse_args([cmd, "--seed", "4", "--seeds", "2"])
        assert (a.seed, a.seeds) == (4, 2), cmd
    assert parser.parse_args(["run", "--seed", "4"]).seed == 4
    from graspsim.commands.sweeping import seed_range

    assert seed_range(parser.parse_args(["map", "--seed", "4", "--seeds", "3"])) == (4, 5, 6)
    assert seed_range(parser.parse_args(["map", "--seeds", "3"])) == (0, 1, 2)


def test_every_command_has_a_description_and_an_example_that_parses():
    import shlex

    parser, subs = _subparsers()
    assert "graspsim map" in parser.epilog and parser.description
    from graspsim.cli import COMMANDS

    assert sorted(subs) == sorted(c.replace("_", "-") for c in COMMANDS)
    for name, sub in subs.items():
        assert sub.description and sub.description.strip(), name
        assert sub.epilog and f"graspsim {name}" in sub.epilog, name
        examples = [ln.strip() for ln in sub.epilog.splitlines() if ln.strip().startswith(f"graspsim {name}")]
        assert examples, name
        for line in examples:
            args = parser.parse_args(shlex.split(line)[1:])  # parses, runs nothing
            assert args.command == name
        assert f"graspsim {name}" in sub.format_help()  # the epilog is printed as written


def test_one_grammar_for_every_list_of_values():
    """Every option that takes noise levels reads the same forms to the same values, and refuses the same."""
    from graspsim.cli import build_parser

    parser = build_parser()
    want = (0.0, 2.0, 4.0, 6.0, 8.0, 10.0)
    assert parser.parse_args(["map", "--input-noise", "0:10:6"]).input_levels == want
    assert parser.parse_args(["map", "--output-noise", "0,2,4,6,8,10"]).output_levels == want
    assert parser.parse_args(["reproduce", "--map-input-noise", "0:10:6"]).map_input_noise == want
    assert parser.parse_args(["identify", "--noise", "0:10:6"]).noise == want
    assert parser.parse_args(["mpc-study", "--applied-horizons", "0.1:0.5:5"]).applied_horizons == (
        0.1, 0.2, 0.3, 0.4, 0.5)
    # a command that runs one condition takes one level, in the same grammar
    assert parser.parse_args(["run", "--input-noise", "5"]).input_noise == 5.0
    assert parser.parse_args(["mismatch", "--input-noise", "5:5:1"]).noise_in == 5.0
    assert parser.parse_args(["crosscheck", "--output-noise", "2"]).output_noise == 2.0
    for argv in (["map", "--input-noise", "0:200:3"], ["identify", "--noise", "0:200:3"],
                 ["reproduce", "--map-output-noise", "0:200:3"], ["run", "--input-noise", "0,5"],
                 ["mismatch", "--output-noise", "1,2"], ["map", "--input-noise", "0,0"]):
        with pytest.raises(SystemExit) as exc:
            parser.parse_args(argv)
        assert exc.value.code == 2, argv


def test_controllers_is_a_comma_list_in_every_command():
    from graspsim.cli import build_parser

    parser = build_parser()
    text = "pid,mpc@terminal_weights=[1,0.1],fldb@settling_time=0.2"
    for cmd in ("map", "mismatch", "reproduce", "crosscheck"):
        assert parser.parse_args([cmd, "--controllers", text]).controllers == text, cmd
    with pytest.raises(SystemExit):  # one value: specs are separated by commas, not spaces
        parser.parse_args(["crosscheck", "--controllers", "pid", "fldb"])


@pytest.mark.parametrize("cmd, name", [("bench", "bench.json"), ("tune-pid", "tune_pid.json")])
def test_out_is_a_folder_in_every_command(cmd, name, tmp_path):
    """--out names a folder; a file name is refused before any work, naming the folder to give."""
    target = tmp_path / "docs" / name
    proc = subprocess.run([sys.executable, "-m", "graspsim", cmd, "--out", str(target)], capture_output=True,
                          text=True, cwd=tmp_path, timeout=300)
    lines = [ln for ln in proc.stderr.splitlines() if ln.strip()]
    assert proc.returncode == 2 and len(lines) == 1, proc.stderr
    assert f"--out: got '{target}'" in lines[0] and "allowed: a folder" in lines[0]
    assert f"--out {tmp_path / 'docs'}" in lines[0]
    assert not (tmp_path / "docs").exists()


def test_tune_pid_writes_its_json_into_the_out_folder(tmp_path, capsys):
    out = tmp_path / "tune"
    assert main(["tune-pid", "--particles", "2", "--iterations", "0", "--skip-grid", "--tune-sample-period", "1e-3",
                 "--threads", "1", "--t-final", "2", "--hold-start", "0.5", "--hold-end", "1", "--ramp-down-end",
                 "1.5", "--corner-width", "0.1", "--out", str(out)]) == 0
    printed = json.loads(capsys.readouterr().out)
    assert json.loads((out / "tune_pid.json").read_text()) == printed
