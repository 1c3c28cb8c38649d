"""issue 23, rows 1-5 (and issue 24's overwrite rule): nothing is written outside ``--out``.
A name a file supplies is one safe path component; report's clean-up touches only its own
sweep folder; an input is never the ``--out`` that ``--overwrite`` replaces; the parents of the
home folder are protected; a supervised child ends when its parent is killed."""

from __future__ import annotations

import contextlib
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from compare.cli import main as compare_main
from compare.engine.cli import main as sweep_main
from compare.experiments import load_experiment
from compare.seeds.plan import load_plan
from mfg.runs.config import UserInputError
from mfg.runs.results import MARKER, check_out_dir, write_json

ROOT = Path(__file__).resolve().parents[1]


def _files(root: Path) -> set[Path]:
    return {p for p in root.rglob("*")}


def _experiment(folder: Path, name: str) -> Path:
    path = folder / "exp.toml"
    path.write_text(f'name = "{name}"\ntitle = "t"\nfigure = "aoi_vs"\nx = "num_uavs"\n'
                    'methods = ["greedy"]\nseeds = [0]\n[set]\nnum_sensors = 6\n'
                    'episode_slots = 8\n[grid]\nnum_uavs = [2]\n[budget]\neval_episodes = 2\n')
    return path


BAD_NAMES = ["/tmp/elsewhere/settings", "../../x/settings", "a/b", "..", ".hidden", "",
             "x" * 101]


@pytest.mark.parametrize("name", BAD_NAMES)
def test_an_experiment_name_that_is_a_path_is_refused(tmp_path, name):
    with pytest.raises(UserInputError) as err:
        load_experiment(_experiment(tmp_path, name))
    assert "name = " in str(err.value) and "'/'" in str(err.value)


@pytest.mark.parametrize("name", BAD_NAMES)
def test_a_plan_name_that_is_a_path_is_refused(tmp_path, name):
    plan = tmp_path / "plan.toml"
    plan.write_text(f'name = "{name}"\ntitle = "x"\nmethods = ["greedy"]\nseeds = [0, 1]\n')
    with pytest.raises(UserInputError) as err:
        load_plan(plan)
    assert str(plan) in str(err.value) and "name = " in str(err.value)


def test_sweep_with_a_path_name_writes_nothing_anywhere(tmp_path, capsys):
    # In process (tests/test_sweep.py runs the command itself for its exit code)
    target = tmp_path / "elsewhere"
    exp = _experiment(tmp_path, "../elsewhere/settings")
    before = _files(tmp_path)
    assert sweep_main([str(exp), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1, err
    assert not target.exists() and _files(tmp_path) == before


def test_seeds_with_a_path_name_is_one_line_and_writes_nothing(tmp_path, capsys):
    plan = tmp_path / "plan.toml"
    plan.write_text('name = "a/b"\ntitle = "x"\nmethods = ["greedy"]\nseeds = [0, 1]\n'
                    '[set]\nnum_uavs = 2\nnum_sensors = 4\nepisode_slots = 4\n'
                    '[budget]\neval_episodes = 2\n')
    before = _files(tmp_path)
    assert compare_main(["seeds", str(plan), "--out", str(tmp_path / "out")]) == 2
    assert "name = 'a/b'" in capsys.readouterr().err
    assert _files(tmp_path) == before


def test_report_leaves_a_folder_that_is_not_a_sweep_alone(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    exp = _experiment(tmp_path, "mine")
    runs = tmp_path / "runs"
    (runs / "mine").mkdir(parents=True)
    mine = runs / "mine" / "requested.toml"
    mine.write_text("the user's own file\n")
    (runs / "mine" / "notes.txt").write_text("x")
    code = compare_main(["report", str(exp), "--budget", "tiny", "--runs", str(runs),
                         "--out", str(tmp_path / "pages")])
    assert code == 2 and "not a sweep folder" in capsys.readouterr().err
    assert mine.read_text() == "the user's own file\n"
    assert not list(runs.glob(".*requested.toml"))


def _results_folder(path: Path) -> Path:
    path.mkdir(parents=True)
    write_json(path / MARKER, {"written_by": "mfaoi", "argv": ["solve-mfg"]})
    return path


def test_evaluate_mfg_never_overwrites_the_solution_it_reads(tmp_path, capsys):
    solution = _results_folder(tmp_path / "sol")
    (solution / "solution.npz").write_bytes(b"precious")
    for out in (solution, solution / "inside"):
        code = compare_main(["evaluate-mfg", "--solution", str(solution), "--out", str(out),
                             "--overwrite"])
        err = capsys.readouterr().err
        assert code == 2 and "--solution" in err and err.count("\n") == 1, err
        assert (solution / "solution.npz").read_bytes() == b"precious"


def test_a_parent_of_the_home_folder_is_never_replaced(tmp_path, monkeypatch):
    home = tmp_path / "top" / "home"
    home.mkdir(parents=True)
    _results_folder_marker = tmp_path / "top" / MARKER
    write_json(_results_folder_marker, {"written_by": "mfaoi"})
    monkeypatch.setenv("HOME", str(home))
    monkeypatch.chdir(tmp_path)
    with pytest.raises(UserInputError, match="a parent of the home folder"):
        check_out_dir(tmp_path / "top", overwrite=True)
    assert home.is_dir()


CHILD = """
import os, sys, time
from mfg.runs.commandline import run_command
def main(argv):
    open(sys.argv[1] + ".pid", "w").write(str(os.getpid()))
    open(sys.argv[1], "w").write("started")
    try:
        time.sleep(120)
    except KeyboardInterrupt:
        open(sys.argv[1], "w").write("stopped")
        raise
    return 0
sys.exit(run_command(main, "child"))
"""

PARENT = """
import sys
from pathlib import Path
from compare.engine.supervise import Supervisor
out = Path(sys.argv[1])
Supervisor().run([sys.executable, "-c", sys.argv[2], str(out / "state")], out / "o", out / "e")
"""


def _wait(predicate, seconds: float) -> bool:
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(0.1)
    return False


def test_a_supervised_child_ends_when_its_parent_is_killed(tmp_path):
    """The sweep's supervisor (and so seed_pool's, the same class): SIGKILL of the parent
    stops the child as Ctrl-C would, instead of leaving it training as an orphan."""
    state = tmp_path / "state"
    parent = subprocess.Popen([sys.executable, "-c", PARENT, str(tmp_path), CHILD], cwd=ROOT,
                              env={**os.environ, "PYTHONPATH": str(ROOT)})
    try:
        assert _wait(lambda: state.is_file() and state.read_text() == "started", 60)
        parent.send_signal(signal.SIGKILL)
        parent.wait(10)
        assert _wait(lambda: state.read_text() == "stopped", 30), "the child runs on"
    finally:
        parent.kill()
        pid = tmp_path / "state.pid"
        if pid.is_file():  # a child left running by a failure: end it, by its id
            with contextlib.suppress(ProcessLookupError, ValueError):
                os.kill(int(pid.read_text()), signal.SIGKILL)


def test_overwrite_refuses_a_folder_another_command_wrote(tmp_path, capsys):
    """issue 24 row 7: ``solve-mfg --overwrite`` deleted a trained run without a word."""
    from mfg.cli import main as solve_main
    from rl.cli import main as train_main

    out = tmp_path / "run"
    assert train_main(["--algo", "greedy", "--set", "num_uavs=2", "--set", "num_sensors=4",
                       "--set", "episode_slots=4", "--eval-episodes", "2", "--no-progress",
                       "--out", str(out)]) == 0
    capsys.readouterr()
    before = {p: p.read_bytes() for p in out.rglob("*") if p.is_file()}
    assert solve_main(["--out", str(out), "--overwrite"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "written by train-rl" in err, err
    assert {p: p.read_bytes() for p in out.rglob("*") if p.is_file()} == before
    # the same command replaces its own folder
    assert train_main(["--algo", "rstd", "--set", "num_uavs=2", "--set", "num_sensors=4",
                       "--set", "episode_slots=4", "--eval-episodes", "2", "--no-progress",
                       "--out", str(out), "--overwrite"]) == 0


def test_a_folder_whose_marker_names_no_command_stays_replaceable(tmp_path):
    """Folders written before the command was recorded: any mfaoi command replaces them."""
    from mfg.runs.results import set_command

    old = _results_folder(tmp_path / "old")
    write_json(old / MARKER, {"written_by": "mfaoi", "argv": ["train-rl"]})
    set_command("solve-mfg")
    try:
        assert check_out_dir(old, overwrite=True) == old
    finally:
        set_command(None)


def test_the_rule_is_only_for_the_supervisors_own_child(tmp_path):
    """A variable inherited through a program that is not ours names a live process that is
    not the parent: the child runs on normally instead of stopping at once."""
    code = ("import os, sys\n"
            "from mfg.runs.commandline import run_command\n"
            "sys.exit(run_command(lambda argv: 0, 'child'))\n")
    env = {**os.environ, "PYTHONPATH": str(ROOT), "MFAOI_SUPERVISOR_PID": "1"}
    proc = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True,
                          text=True, timeout=60, cwd=ROOT)
    assert proc.returncode == 0, proc.stderr
