"""solve-mfg end to end: outputs, summary, resolved config round trip, and bad input."""

import json
import subprocess
import sys

import numpy as np
import pytest

from mfg.cli import main
from mfg.solve_run import load_configs

SMALL = ["--set", "solver.n=12", "--set", "episode_slots=8", "--set", "num_sensors=15",
         "--set", "layout=normal"]
PROPORTIONAL = ["--set", "solver.polling=proportional"]


@pytest.fixture(scope="module")
def both_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("runs") / "both"
    # the cooperative optimum exists for the proportional model only (not the default)
    assert main([*SMALL, *PROPORTIONAL, "--mode", "both", "--out", str(out)]) == 0
    return out


def test_outputs_and_summary(both_run):
    sol = np.load(both_run / "solution.npz")
    assert set(sol.files) == {"x", "y", "t", "m", "vx", "vy", "u", "aoi", "sensors",
                              "config_sha256"}
    K = sol["vx"].shape[0]
    assert sol["m"].shape == (K + 1, 12, 12) and sol["t"].shape == (K + 1,)
    assert sol["aoi"].shape == (K + 1, 15) and sol["sensors"].shape == (15, 2)
    h = sol["x"][1] - sol["x"][0]
    assert np.allclose(sol["m"].sum(axis=(1, 2)) * h * h, 1.0, atol=1e-12, rtol=0)
    def no_nan(name):
        raise AssertionError(f"summary.json holds {name}: not strict JSON")

    s = json.loads((both_run / "summary.json").read_text(), parse_constant=no_nan)
    for mode in ("nash", "cooperative"):
        r = s["results"][mode]
        assert r["converged"] and r["final_exploitability"] >= 0
        assert r["max_mass_error"] < 1e-12 and r["min_density"] >= 0
        assert len(r["exploitability_history"]) == r["iterations"]
    assert s["price_of_anarchy"] >= 1.0
    assert "nlp" not in s["results"]["cooperative"]  # n = 12 > nlp_max_n: optimality system
    assert s["versions"]["casadi"] and s["wall_time_s"] > 0
    for fig in ("density_nash.png", "velocity_cooperative.png", "aoi.png", "convergence.png",
                "config.toml", "seed.txt", "versions.json"):
        assert (both_run / fig).stat().st_size > 0


def test_resolved_config_reloads_to_the_same_settings(both_run):
    scenario, solver = load_configs(str(both_run / "config.toml"), [])
    assert solver.n == 12 and scenario.num_sensors == 15 and scenario.layout == "normal"


@pytest.mark.parametrize("args, msg", [
    (["--set", "solver.n=2"], "solver.n = 2 is out of range"),
    (["--set", "solver.method=newton"], "solver.method = 'newton' is not allowed"),
    (["--set", "solver.transport=upwind"], "solver.transport = 'upwind' is not allowed"),
    (["--set", "solver.transport=explicit", "--set", "solver.substeps=1", "--set",
      "solver.n=128"], "solver.substeps = 1 is too few for explicit transport"),
    (["--set", "v_max=-1"], "v_max = -1.0 is out of range"),
    (["--set", "solver.bogus=1"], "unknown config key 'solver.bogus'"),
    (["--mode", "selfish"], "invalid choice"),
    (["--set", "solver.cooperative=nlp", "--set", "solver.n=40"], "nlp_max_n"),
    (["--set", "solver.n=512", "--set", "episode_slots=400"], "problem too large"),
    (["--config", "/nonexistent.toml"], "does not exist"),
    (["--set", "layout=file"], "layout_file"),
])
def test_bad_input_exit_2_one_line_no_folder(tmp_path, capsys, args, msg):
    out = tmp_path / "never"
    try:
        rc = main([*args, "--out", str(out)])
    except SystemExit as exc:  # argparse's own errors (unknown choice) exit from the parser
        rc = exc.code
    assert rc == 2
    err = capsys.readouterr().err
    assert msg in err and err.count("\n") == 1 and "Traceback" not in err
    assert not out.exists() and not list(tmp_path.iterdir())


def test_console_script_bad_mode_exit_code(tmp_path):
    r = subprocess.run([sys.executable, "-m", "mfg.cli", "--mode", "x", "--out",
                        str(tmp_path / "o")], capture_output=True, text=True)
    assert r.returncode == 2 and r.stderr.count("\n") == 1


def test_existing_out_folder_refused(tmp_path, capsys):
    (tmp_path / "o").mkdir()
    assert main([*SMALL, "--out", str(tmp_path / "o")]) == 2
    assert "already exists" in capsys.readouterr().err


def test_cooperative_on_a_coarse_grid_runs_the_full_nlp_too(tmp_path):
    out = tmp_path / "coop"
    args = ["--set", "solver.n=5", "--set", "episode_slots=4", "--set", "num_sensors=6",
            *PROPORTIONAL, "--mode", "cooperative", "--no-figures", "--out", str(out)]
    assert main(args) == 0
    s = json.loads((out / "summary.json").read_text())
    r = s["results"]["cooperative"]
    assert r["nlp"]["return_status"] == "Solve_Succeeded"
    assert r["nlp"]["objective"] == pytest.approx(r["objective"], rel=1e-5)
    assert r["nlp"]["objective"] <= r["objective"] * (1 + 1e-8)


@pytest.mark.parametrize("text, msg", [
    ("solver = 3\n", "solver must be a table"),
    ("num_uavs = 10\n[solver]\nn = 1\n", "solver.n = 1 is out of range"),
    ("[solver]\ndamping = 0.0\n", "solver.damping = 0.0 is out of range"),
    ("num_uavs = \n", "not valid TOML"),
])
def test_bad_config_file_exit_2_no_folder(tmp_path, capsys, text, msg):
    cfg = tmp_path / "bad.toml"
    cfg.write_text(text)
    assert main(["--config", str(cfg), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert msg in err and err.count("\n") == 1
    assert not (tmp_path / "o").exists()


def test_config_file_solver_table_and_set_override(tmp_path):
    cfg = tmp_path / "ok.toml"
    cfg.write_text("num_sensors = 7\nlayout = 'square'\n[solver]\nn = 10\nrtol = 0.01\n")
    scenario, solver = load_configs(str(cfg), ["solver.n=14", "num_uavs=5"])
    assert (scenario.num_sensors, scenario.layout, scenario.num_uavs) == (7, "square", 5)
    assert (solver.n, solver.rtol) == (14, 0.01)
