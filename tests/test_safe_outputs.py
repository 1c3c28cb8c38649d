"""What --overwrite may delete, two runs on one --out, and SIGTERM (issue 11, rows 1, 2, 6).

Every refusal is exit 2 with one line, and a sentinel file in the target, in the working
folder and in its parent is still there afterwards."""

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from compare.cli import main as compare_main
from mfg.cli import main as solve_main
from mfg.runs.config import UserInputError
from mfg.runs.results import MARKER, check_out_dir, out_lock, results_dir
from rl.cli import main as train_main

SMALL_MFG = ["--set", "solver.n=8", "--set", "episode_slots=4", "--set", "num_sensors=5",
             "--set", "num_uavs=3", "--no-figures"]
HEUR = ["--algo", "rstd", "--set", "num_uavs=2", "--set", "num_sensors=4",
        "--set", "episode_slots=4", "--eval-episodes", "2", "--no-progress"]


def _tree(root: Path) -> dict[str, bytes]:
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*"))
            if p.is_file()}


@pytest.fixture
def places(tmp_path, monkeypatch):
    """A parent folder with a working folder inside, a fake home, a git checkout and a
    folder of the user's own, each holding a sentinel; the cwd is the working folder."""
    parent = tmp_path / "parent"
    work = parent / "work"
    home = tmp_path / "home"
    repo = tmp_path / "repo"
    mine = tmp_path / "mine"
    for d in (work, home, repo / ".git", mine):
        d.mkdir(parents=True)
    for d in (parent, work, home, repo, mine):
        (d / "sentinel.txt").write_text("do not delete")
    (repo / ".git" / "HEAD").write_text("ref: refs/heads/main\n")
    monkeypatch.setenv("HOME", str(home))
    monkeypatch.chdir(work)
    return tmp_path


COMMANDS = {
    "solve-mfg": lambda out: solve_main([*SMALL_MFG, "--overwrite", "--out", out]),
    "train-rl heuristic": lambda out: train_main([*HEUR, "--overwrite", "--out", out]),
    "train-rl learner": lambda out: train_main(["--algo", "ppo", "--train-episodes", "1",
                                                "--no-progress", "--overwrite", "--out", out]),
    "evaluate-mfg": lambda out: compare_main(["evaluate-mfg", "--solution", "nowhere",
                                              "--overwrite", "--out", out]),
}
TARGETS = {".": "working folder", "": "empty", "..": "parent of the working folder",
           "HOME": "home folder", "PARENT": "parent of the working folder",
           "REPO": "git checkout", "MINE": "not written by this tool"}


@pytest.mark.parametrize("command", list(COMMANDS))
def test_overwrite_deletes_nothing_the_tool_did_not_write(places, capsys, command):
    before = _tree(places)
    subs = {"HOME": str(places / "home"), "PARENT": str(places / "parent"),
            "REPO": str(places / "repo"), "MINE": str(places / "mine")}
    for target, why in TARGETS.items():
        assert COMMANDS[command](subs.get(target, target)) == 2, target
        err = capsys.readouterr().err
        assert why in err and "--out" in err and err.count("\n") == 1, (target, err)
        assert _tree(places) == before, target  # nothing deleted, nothing written


def test_the_root_is_never_a_results_folder():
    with pytest.raises(UserInputError, match="file-system root"):
        check_out_dir("/", overwrite=True)


def test_overwrite_replaces_a_folder_the_tool_wrote(tmp_path):
    out = tmp_path / "run"
    assert train_main([*HEUR, "--out", str(out)]) == 0
    assert (out / MARKER).is_file()
    first = (out / "episodes.csv").read_bytes()
    assert train_main([*HEUR, "--out", str(out)]) == 2  # not without --overwrite
    assert train_main([*HEUR, "--set", "seed=3", "--overwrite", "--out", str(out)]) == 0
    assert (out / "episodes.csv").read_bytes() != first
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run"]  # nothing left beside it


def test_a_folder_written_meanwhile_is_never_replaced(tmp_path):
    """Whichever run finishes first keeps --out: the other one refuses to replace it."""
    out = tmp_path / "run"
    with pytest.raises(UserInputError, match="written by another run"), \
            results_dir(out, config={"a": 1}, seed=0) as stage:
        (stage / "mine.txt").write_text("second")
        out.mkdir()  # another writer got there first
        (out / "theirs.txt").write_text("first")
    assert [p.name for p in out.iterdir()] == ["theirs.txt"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run"]  # stage removed


def test_a_second_run_on_a_locked_out_is_refused(tmp_path, capsys):
    out = tmp_path / "run"
    with out_lock(out):
        for overwrite in ([], ["--overwrite"]):
            assert solve_main([*SMALL_MFG, *overwrite, "--out", str(out)]) == 2
            assert "being written by another run" in capsys.readouterr().err
            assert train_main([*HEUR, *overwrite, "--out", str(out)]) == 2
            assert "being written by another run" in capsys.readouterr().err
    assert not out.exists()
    assert solve_main([*SMALL_MFG, "--out", str(out)]) == 0  # the lock is gone with its holder
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run"]


def _wait_for(predicate, proc, seconds=120.0):
    end = time.monotonic() + seconds
    while not predicate():
        assert proc.poll() is None, proc.communicate()
        assert time.monotonic() < end, "timed out"
        time.sleep(0.05)


def _start(args, cwd):
    env = {**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parents[1])}
    return subprocess.Popen([sys.executable, "-m", *args], cwd=cwd, env=env, text=True,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE)


def test_two_solves_on_one_out_and_sigterm_leave_the_working_folder_clean(tmp_path, capsys):
    """A long solve holds --out: a second solve there exits 2 at once. SIGTERM then stops the
    first as Ctrl-C would: exit 130, no partial folder, lock or CasADi JIT file anywhere in
    the working folder."""
    (tmp_path / "sentinel.txt").write_text("keep")
    long = ["--set", "solver.n=24", "--set", "solver.method=fictitious", "--set",
            "solver.rtol=0", "--set", "solver.max_iter=100000", "--no-figures"]
    proc = _start(["mfg.cli", *long, "--out", "res"], tmp_path)
    try:
        _wait_for(lambda: any(p.name.startswith(".res.partial-") for p in tmp_path.iterdir()),
                  proc)
        # The second solve runs in this process: the lock is the first one's, held across
        # processes; only the first needs its own process (to receive SIGTERM).
        assert solve_main([*SMALL_MFG, "--out", str(tmp_path / "res")]) == 2
        err = capsys.readouterr().err
        assert "being written by another run" in err and err.count("\n") == 1
        time.sleep(1.0)  # into the iterations (the JIT compiled)
        assert proc.poll() is None
        proc.send_signal(signal.SIGTERM)
        _, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    assert proc.returncode == 130, err
    assert "interrupted" in err and "Traceback" not in err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["sentinel.txt"]


def test_sigterm_on_train_rl_keeps_a_resumable_run(tmp_path):
    tiny = ["--algo", "ppo", "--set", "num_uavs=2", "--set", "num_sensors=4",
            "--set", "episode_slots=4", "--set", "ppo.hidden=8", "--set", "ppo.num_envs=2",
            "--set", "ppo.num_minibatches=1", "--set", "ppo.epochs=1", "--eval-episodes", "2",
            "--no-progress"]
    proc = _start(["rl.cli", *tiny, "--train-episodes", "1000000", "--checkpoint-every", "2",
                   "--out", "run"], tmp_path)
    work = tmp_path / ".run.training"
    try:
        _wait_for(lambda: (work / "checkpoint.pt").is_file(), proc)
        proc.send_signal(signal.SIGTERM)
        _, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    assert proc.returncode == 130, err
    assert "continue with --resume" in err and "Traceback" not in err
    assert sorted(p.name for p in tmp_path.iterdir()) == [".run.training"]
    # The resume runs in this process (SIGTERM is what needed the child process).
    assert train_main(["--algo", "ppo", "--resume", "--train-episodes", "2", "--no-progress",
                       "--out", str(tmp_path / "run")]) == 0
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run"]
