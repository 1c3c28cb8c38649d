"""A solution carries its provenance like a checkpoint (issue 36, rows 2, 3 and 9): the digest
of the config it was solved with is in its npz, so an edited config.toml is refused; arrays
outside their physical range are refused; a FIFO is named as one. By every reader:
evaluate-mfg, density, certify and the learner's guide, each one line and exit 2."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest

from compare.cli import main as compare_main
from mfg.cli import main as solve_main
from mfg.runs.config import UserInputError
from mfg.system.scenario import Scenario
from rl.guide import load_guide
from rl.train_config import PPOConfig
from tests.tiny_runs import solution_copy

TINY = ["--set", "num_uavs=2", "--set", "num_sensors=4", "--set", "episode_slots=4",
        "--set", "solver.n=8", "--set", "solver.polling=proportional", "--no-figures",
        "--no-progress"]
SCENARIO = Scenario(num_uavs=2, num_sensors=4, episode_slots=4)
READERS = {  # every command that reads a solution, with the options it needs
    "evaluate-mfg": ["evaluate-mfg", "--eval-episodes", "2"],
    "density": ["density", "--eval-episodes", "1"],
    "certify": ["certify", "--set", "certify.sizes=2", "--set", "certify.episodes=2"],
}


@pytest.fixture(scope="module")
def solution(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("sol") / "mfg"
    assert solve_main([*TINY, "--out", str(out)]) == 0
    return out


def _refused_by_every_reader(folder: Path, tmp_path: Path, capsys, fragment: str) -> None:
    for name, argv in READERS.items():
        out = tmp_path / f"out-{name}"
        code = compare_main([*argv, "--solution", str(folder), "--out", str(out)])
        err = capsys.readouterr().err
        assert code == 2 and err.count("\n") == 1 and fragment in err, (name, err)
        assert "Traceback" not in err and not out.exists()
    cfg = PPOConfig(guide="kl", guide_solution=str(folder))
    with pytest.raises(UserInputError, match=fragment.replace("(", r"\(")):
        load_guide(cfg, SCENARIO)


def test_an_edited_config_is_refused_by_every_reader(solution, tmp_path, capsys):
    folder = solution_copy(solution, tmp_path)
    cfg = folder / "config.toml"
    cfg.write_text(cfg.read_text().replace("num_uavs = 2", "num_uavs = 40"))
    _refused_by_every_reader(folder, tmp_path, capsys, "edited after the solve")


def test_an_edited_polling_model_is_refused_by_the_guide(solution, tmp_path):
    folder = solution_copy(solution, tmp_path)
    cfg = folder / "config.toml"
    text = cfg.read_text()
    assert 'polling = "proportional"' in text
    cfg.write_text(text.replace('polling = "proportional"', 'polling = "matching"'))
    with pytest.raises(UserInputError, match="edited after the solve"):
        load_guide(PPOConfig(guide="warm+kl", guide_solution=str(folder)), SCENARIO)


def test_the_layout_of_the_config_is_free(solution, tmp_path, capsys):
    folder = solution_copy(solution, tmp_path)
    cfg = folder / "config.toml"
    cfg.write_text("# a comment\n\n" + cfg.read_text())  # same values
    assert compare_main([*READERS["evaluate-mfg"], "--solution", str(folder), "--out",
                         str(tmp_path / "e")]) == 0


@pytest.mark.parametrize(("arrays", "fragment"), [
    (lambda d: {"m": -d["m"]}, "the density m is negative"),
    (lambda d: {"m": 2 * d["m"]}, "the density's mass is 2"),
    (lambda d: {"aoi": -1.0 - d["aoi"]}, "the expected ages aoi are negative"),
    (lambda d: {"t": d["t"][::-1].copy()}, "the times t do not increase from 0"),
    (lambda d: {"x": d["x"] * 1.5}, "cell centres"),
    (lambda d: {"sensors": d["sensors"] + 1e4}, "sensors lie outside the area"),
])
def test_arrays_outside_their_physical_range_are_refused(solution, tmp_path, capsys,
                                                         arrays, fragment):
    with np.load(solution / "solution.npz") as d:
        folder = solution_copy(solution, tmp_path, **arrays(d))
    _refused_by_every_reader(folder, tmp_path, capsys, fragment)


def test_a_solution_without_a_digest_is_refused(solution, tmp_path, capsys):
    folder = solution_copy(solution, tmp_path)
    with np.load(solution / "solution.npz") as d:
        data = {k: d[k] for k in d.files if k != "config_sha256"}
    np.savez(folder / "solution.npz", **data)
    _refused_by_every_reader(folder, tmp_path, capsys, "records no digest")


def test_a_fifo_is_named_as_what_it_is(tmp_path, capsys):
    fifo = tmp_path / "fifo"
    os.mkfifo(fifo)
    with pytest.raises(UserInputError, match="is not a regular file .a FIFO"):
        load_guide(PPOConfig(guide="kl", guide_solution=str(fifo)), SCENARIO)
    code = compare_main([*READERS["evaluate-mfg"], "--solution", str(fifo), "--out",
                         str(tmp_path / "e")])
    err = capsys.readouterr().err
    assert code == 2 and "FIFO" in err and err.count("\n") == 1
