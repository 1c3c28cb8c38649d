"""Progress off a terminal (issue 24, item 5): plain lines at intervals from one helper
(mfg.runs.progress), so that nohup, batch jobs and log files see long work advance."""

import io
import sys
import time

from mfg.runs.progress import INTERVAL_ENV, duration, progress


class _Terminal(io.StringIO):
    def isatty(self) -> bool:
        return True


def test_plain_lines_off_a_terminal_count_time_and_postfix():
    buf = io.StringIO()
    with progress(4, "train", file=buf, prog="train-rl", interval_s=0.0) as bar:
        for _ in range(4):
            bar.update(1)
            bar.set_postfix(avg_aoi="7.412")
    lines = buf.getvalue().splitlines()
    assert lines[0].startswith("train-rl: train 1/4 ep (25%), 0 s elapsed")
    assert lines[1].startswith("train-rl: train 2/4 ep (50%), ")
    assert lines[-1].startswith("train-rl: train 4/4 ep (100%), ")
    assert lines[-1].endswith("avg_aoi=7.412") and "\r" not in buf.getvalue()


def test_plain_lines_come_at_intervals_not_per_update():
    buf = io.StringIO()
    with progress(1000, "evaluate", file=buf, interval_s=3600.0) as bar:
        for _ in range(1000):
            bar.update(1)
    assert buf.getvalue() == ""  # shorter than an interval: nothing to say
    slow = io.StringIO()
    with progress(3, "evaluate", file=slow, interval_s=0.05) as bar:
        for _ in range(3):
            time.sleep(0.06)
            bar.update(1)
    lines = slow.getvalue().splitlines()
    assert lines[0].startswith("evaluate 1/3 ep (33%), 0 s elapsed, about ")
    assert lines[-1].startswith("evaluate 3/3 ep (100%), 0 s elapsed")


def test_an_error_ends_the_lines_without_a_last_one():
    buf = io.StringIO()
    try:
        with progress(3, "evaluate", file=buf, interval_s=0.0) as bar:
            bar.update(1)
            raise ValueError("bad input")
    except ValueError:
        pass
    assert len(buf.getvalue().splitlines()) == 1


def test_a_terminal_gets_a_bar_and_no_progress_gets_nothing():
    tty = _Terminal()
    with progress(3, "x", file=tty) as bar:
        bar.update(3)
    assert "\r" in tty.getvalue() and "3/3" in tty.getvalue()  # tqdm's bar
    quiet = io.StringIO()
    with progress(3, "x", file=quiet, enabled=False) as bar:
        bar.update(3)
    assert quiet.getvalue() == ""


def test_unknown_totals_and_durations_read_plainly():
    buf = io.StringIO()
    with progress(None, "nash", unit="it", file=buf, interval_s=0.0) as bar:
        bar.update(2)
    assert buf.getvalue().splitlines()[-1].startswith("nash 2 it, ")
    assert [duration(s) for s in (4.2, 65, 3725)] == ["4 s", "1 min 5 s", "1 h 2 min"]


def test_a_learner_prints_progress_when_stderr_is_a_log(tmp_path, monkeypatch, capsys):
    """train-rl with stderr captured (not a terminal) prints training and evaluation lines."""
    from rl.cli import main

    monkeypatch.setenv(INTERVAL_ENV, "0")
    assert main(["--algo", "mfhppo", "--set", "num_uavs=2", "--set", "num_sensors=4",
                 "--set", "episode_slots=4", "--set", "ppo.hidden=8", "--set",
                 "ppo.lstm_hidden=8", "--set", "ppo.num_envs=2", "--set", "ppo.seq_len=2",
                 "--set", "ppo.num_minibatches=1", "--set", "ppo.epochs=1",
                 "--train-episodes", "4", "--eval-episodes", "2",
                 "--out", str(tmp_path / "run")]) == 0
    err = capsys.readouterr().err
    assert "train-rl: train 2/4 ep (50%)" in err and "train-rl: train 4/4 ep (100%)" in err
    assert "train-rl: evaluate mfhppo 2/2 ep (100%)" in err
    # the number on the line is labelled: this update's training episodes, and the mean
    # over the updates it averages (issue 37: an unlabelled trailing mean misled)
    import re

    assert re.search(r"train 4/4 ep \(100%\).*training avg AoI \d+\.\d{3} s this update,"
                     r" \d+\.\d{3} s over the last 2 updates", err), err
    assert "avg_aoi=" not in err


def test_solve_mfg_says_it_compiles(tmp_path, capsys):
    from mfg.cli import main
    from mfg.hamiltonian import grid_kernel

    grid_kernel.cache_clear()  # as in a fresh process
    sets = ["--set", "solver.n=8", "--set", "num_sensors=3", "--set", "episode_slots=4",
            "--no-figures"]
    assert main([*sets, "--out", str(tmp_path / "a")]) == 0
    assert "solve-mfg: compiling the solver's kernels" in capsys.readouterr().err
    assert main([*sets, "--out", str(tmp_path / "b")]) == 0
    assert "compiling" not in capsys.readouterr().err  # compiled once per process


def test_a_sweep_cell_says_it_is_still_running(tmp_path, monkeypatch, capsys):
    from compare.engine.supervise import Supervisor

    monkeypatch.setenv(INTERVAL_ENV, "0.2")
    code = Supervisor().run([sys.executable, "-c", "import time; time.sleep(1.0)"],
                            tmp_path / "out", tmp_path / "err", label="mfhppo__seed=0")
    assert code == 0
    assert "mfaoi-sweep: mfhppo__seed=0: still running, " in capsys.readouterr().err
