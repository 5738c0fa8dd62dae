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


def test_run_writes_trajectory_and_config(tmp_path):
    out = tmp_path / "run"
    assert main(["run", "--input-noise", "1", "--output-noise", "1", "--seed", "3", "--t-final", "12", "--out", str(out)]) == 0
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
                 "--tune-sample-period", "1e-3", "--workers", "1"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["pso"]["n_evaluations"] == 6 and out["grid"]["n_evaluations"] == 8
    assert out["pso"]["J"] > 0 and out["grid"]["J"] > 0


def test_tune_pid_refuses_an_empty_box():
    proc = subprocess.run([sys.executable, "-m", "graspsim", "tune-pid", "--kp", "5", "1"], capture_output=True, text=True)
    assert proc.returncode == 2 and "--kp" in proc.stderr and "Traceback" not in proc.stderr
