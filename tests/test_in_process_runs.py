"""No library code runs our own solver or trainer through a command line (issue 38): a grid
cell's steps record ``python -m mfg.cli --set ...`` / ``python -m rl.cli ...`` for users to
copy, but the engine's child (:func:`compare.engine.steps.run_job`) runs them as library calls
in its own process (the MFG solve and evaluate-mfg, a learner's train-rl); a module command
that is not one of the cell's own steps is refused, never started."""

from __future__ import annotations

import json
import subprocess
from pathlib import Path

import pytest

from compare.engine.cell_runs import cell_commands
from compare.engine.planning import Job, _portable
from compare.engine.steps import run_job, write_job
from compare.experiments import Cell
from rl.run_api import Budget

SCENARIO = (("area", 500.0), ("episode_slots", 8), ("num_sensors", 6), ("num_uavs", 2))
SETTINGS = {
    "mfg": (*SCENARIO, ("solver.jit", False), ("solver.n", 8)),
    "mfhppo": (*SCENARIO, ("ppo.encoder", 8), ("ppo.guide", "none"), ("ppo.hidden", 16),
               ("ppo.lstm_hidden", 16), ("ppo.num_envs", 4), ("ppo.num_minibatches", 2)),
}
OUR_COMMANDS = ("mfg.cli", "rl.cli", "compare.cli", "compare.simulations")
BUDGET = Budget(train_episodes=4, eval_episodes=2)


@pytest.fixture
def started(monkeypatch) -> list[list[str]]:
    """Every process started while the test runs (git's provenance look-up included)."""
    seen: list[list[str]] = []
    real = subprocess.Popen

    class Recording(real):  # type: ignore[misc, valid-type]
        def __init__(self, args, *rest, **kwargs):
            seen.append([args] if isinstance(args, str | bytes) else [str(a) for a in args])
            super().__init__(args, *rest, **kwargs)

    monkeypatch.setattr(subprocess, "Popen", Recording)
    return seen


def stage_of(tmp_path: Path, method: str, extra: tuple[tuple[str, ...], ...] = ()) -> Path:
    cell = Cell("in-process", method, tuple(sorted(SETTINGS[method])), 0)
    commands = tuple(tuple(_portable(c)) for c in cell_commands(cell, BUDGET))
    stage = tmp_path / method
    stage.mkdir()
    write_job(Job(cell, BUDGET, extra + commands), stage)
    return stage


@pytest.mark.parametrize("method", ["mfg", "mfhppo"])
def test_a_cells_solver_and_trainer_run_in_the_childs_own_process(method, tmp_path, started):
    stage = stage_of(tmp_path, method)
    recorded = json.loads((stage / "job.json").read_text())["commands"]
    modules = [c[2] for c in recorded]
    assert modules == (["mfg.cli", "compare.cli"] if method == "mfg" else ["rl.cli"])
    assert run_job(stage) == 0
    summary = json.loads((stage / "run" / "summary.json").read_text())
    assert summary["episodes"] == BUDGET.eval_episodes
    if method == "mfg":
        assert (stage / "solution" / "solution.npz").is_file()
    ours = [argv for argv in started if any(m in argv for m in OUR_COMMANDS)]
    assert ours == []
    assert json.loads((stage / "cell.json").read_text())["commands"] == recorded


def test_a_module_command_that_is_not_a_step_of_the_cell_is_refused(tmp_path, started,
                                                                    capsys):
    smuggled = ("{python}", "-m", "mfg.cli", "--set", "num_uavs=2", "--out", "{cell}/other")
    stage = stage_of(tmp_path, "mfg", (smuggled,))
    assert run_job(stage) != 0
    # (its log file, or pytest's capture, which holds sys.stderr while a test runs)
    said = (stage / "logs" / "0.stderr").read_text() + capsys.readouterr().err
    assert "python -m mfg.cli is not a step of this cell" in said
    assert not (stage / "other").exists() and not (stage / "cell.json").exists()
    assert not (stage / "solution").exists()  # the cell stopped at the refused command
    assert [argv for argv in started if any(m in argv for m in OUR_COMMANDS)] == []
    subprocess.run(["true"], check=True)  # the recorder sees what starts a process
    assert started[-1] == ["true"]
