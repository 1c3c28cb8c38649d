"""A polling model is one registry entry (mfg/polling_models.py): a toy model, registered for
the length of one test, is solved by ``solve-mfg``, flown by ``evaluate-mfg`` and certified by
``certify`` with nothing but its entry: its age model, its simulator rule, its missing
cooperative solver and its default deviations are what each command uses; unregistered, it is
refused again."""

from __future__ import annotations

import json

import numpy as np
import pytest

from compare.certify.certificates import CertifyConfig
from compare.cli import main as compare_main
from mfg.aging import make_age_model
from mfg.cli import main as solve_main
from mfg.polling_models import (
    POLLING_MODELS,
    PollingModel,
    polling_model,
    registered,
    sensor_columns,
)
from mfg.runs.config import UserInputError
from mfg.solution_file import load_solution
from mfg.solver_config import SolverConfig
from mfg.system.scenario import Scenario
from rl.evaluate import evaluate
from rl.mfg_policy import MFGPolicy, polling_rule
from tests.tiny_runs import one_line_error

SMALL = Scenario(num_uavs=3, num_sensors=8, area=500.0, seed=4, episode_slots=8)
SHARP = 0.25  # the toy's fixed polling temperature: near the max-weight limit


def sharp_ages(scenario, cfg, grid, sensors, substeps):
    """The proportional age model at a fixed sharp temperature, every sensor at its expected
    initial age."""
    a0 = np.full(sensors.shape[0], 0.5 * scenario.initial_aoi_max)
    return make_age_model(scenario, grid, sensors, SHARP, substeps), a0


TOY = PollingModel("toy-sharp", sharp_ages, sensor_columns, rules=("max",),
                   controller="the max-weight poll", cooperative=False,
                   deviations="hover,myopic,mfg-max")
SETS = [f"--set={k}={getattr(SMALL, k)}" for k in ("num_uavs", "num_sensors", "area", "seed",
                                                    "episode_slots")]


def test_a_registered_toy_model_is_solved_evaluated_and_certified(tmp_path, capsys):
    sol_dir, ev, cert = tmp_path / "mfg", tmp_path / "ev", tmp_path / "cert"
    solve = [*SETS, "--set=solver.n=8", "--set=solver.jit=false", "--no-figures"]
    with registered(TOY):
        assert polling_model("toy-sharp") is TOY and polling_rule("toy-sharp", None) == "max"
        # no cooperative solver: --mode both is refused, naming the models that have one
        assert solve_main([*solve, "--set=solver.polling=toy-sharp", "--mode", "both",
                           "--out", str(tmp_path / "no")]) == 2
        one_line_error(capsys, "needs solver.polling = 'proportional'", "'toy-sharp'")
        assert solve_main([*solve, "--set=solver.polling=toy-sharp", "--out",
                           str(sol_dir)]) == 0
        assert 'polling = "toy-sharp"' in (sol_dir / "config.toml").read_text()

        # evaluate-mfg flies the entry's rule; another model's rule is refused
        capsys.readouterr()
        assert compare_main(["evaluate-mfg", "--solution", str(sol_dir), "--polling",
                             "sample", "--out", str(tmp_path / "no2")]) == 2
        one_line_error(capsys, "--polling sample", "'toy-sharp'", "--polling max")
        assert compare_main(["evaluate-mfg", "--solution", str(sol_dir), "--eval-episodes",
                             "4", "--out", str(ev)]) == 0
        summary = json.loads((ev / "summary.json").read_text())
        assert summary["polling"] == "max"
        ref = evaluate(MFGPolicy(load_solution(sol_dir), polling="max"), SMALL, 4, SMALL.seed)
        assert summary["avg_aoi_mean"] == pytest.approx(ref.mean, rel=1e-12)

        # certify: the entry's default deviations; one assuming the sampled rule is refused
        base = ["certify", "--solution", str(sol_dir), "--out", str(cert), "--no-progress",
                "--set=certify.sizes=3", "--set=certify.layouts=uniform",
                "--set=certify.train_episodes=0", "--set=certify.eval_episodes=4",
                "--set=certify.select_episodes=2"]
        capsys.readouterr()
        assert compare_main([*base, "--set=certify.deviations=hover,mfg-aware"]) == 2
        one_line_error(capsys, "mfg-aware assumes the proportional", "'toy-sharp'")
        assert not cert.exists()
        assert compare_main(base) == 0
        cell = json.loads((cert / "cells" / "uniform_I3.json").read_text())
        assert cell["polling"] == "toy-sharp"
        assert set(cell["hand"]) == {"hover", "myopic", "mfg-max"}
        assert "v* with the max-weight poll; solver.polling = toy-sharp" in (
            cert / "certify.md").read_text()
    assert "toy-sharp" not in POLLING_MODELS  # unregistered on leaving the block
    with pytest.raises(UserInputError, match="polling = 'toy-sharp' is not allowed"):
        SolverConfig(polling="toy-sharp")


def test_the_registry_refuses_a_second_entry_of_one_name():
    with pytest.raises(ValueError, match="already registered"):
        with registered(TOY), registered(TOY):
            pass
    assert "toy-sharp" not in POLLING_MODELS


def test_auto_deviations_are_the_entrys():
    for model in POLLING_MODELS.values():
        assert ",".join(CertifyConfig().deviation_list(model.name)) == model.deviations
