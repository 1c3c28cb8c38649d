"""issue 23, row 13: messages a user can act on: they name the path and say what it is (a
symbolic link, a file, a FIFO or device), a TOML file with a byte-order mark is read, a stop
counts the runs that run, ranges print as typed, ``--help`` lists keys as ``--set`` takes
them."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest
from tiny_runs import SMALL, greedy_run, one_line_error

from mfg.runs.config import read_toml

ROOT = Path(__file__).resolve().parents[1]




# row 13 --------------------------------------------------------------------------------------
def test_a_symlinked_out_is_called_a_link(tmp_path, capsys):
    assert greedy_run(tmp_path / "real") == 0
    (tmp_path / "link").symlink_to(tmp_path / "real")
    capsys.readouterr()
    assert greedy_run(tmp_path / "link", "--overwrite") == 2
    one_line_error(capsys, "symbolic link")


def test_an_out_that_is_a_file_or_anothers_folder_is_not_offered_overwrite(tmp_path, capsys):
    """--overwrite is advised only where it would replace the folder: a plain file of the
    user's, or a folder another command wrote, is called what it is at once."""
    (tmp_path / "keep.txt").write_text("mine")
    assert greedy_run(tmp_path / "keep.txt") == 2
    err = one_line_error(capsys, "keep.txt", "is a file, not a folder")
    assert "pass --overwrite" not in err
    assert greedy_run(tmp_path / "run") == 0
    capsys.readouterr()
    assert greedy_run(tmp_path / "run") == 2  # ours: --overwrite would replace it
    one_line_error(capsys, "already exists", "pass --overwrite")
    (tmp_path / "solved").mkdir()
    (tmp_path / "solved" / "keep.txt").write_text("mine")
    assert greedy_run(tmp_path / "solved") == 2
    err = one_line_error(capsys, "not written by this tool")
    assert "pass --overwrite" not in err
    assert (tmp_path / "keep.txt").read_text() == "mine"
    assert (tmp_path / "solved" / "keep.txt").read_text() == "mine"


def test_an_out_under_a_file_names_the_file(tmp_path, capsys):
    (tmp_path / "afile").write_text("x")
    assert greedy_run(tmp_path / "afile" / "sub") == 2
    one_line_error(capsys, "afile", "is a file")


@pytest.mark.parametrize("kind", ["fifo", "device"])
def test_a_layout_file_that_is_no_regular_file_is_named_so(tmp_path, capsys, kind):
    path = Path("/dev/zero")
    if kind == "fifo":
        path = tmp_path / "pipe"
        os.mkfifo(path)
    assert greedy_run(tmp_path / "o", "--set", "layout=file", "--set",
                   f"layout_file={path}") == 2
    one_line_error(capsys, str(path), "not a regular file")


def test_a_toml_file_with_a_byte_order_mark_is_read(tmp_path):
    path = tmp_path / "c.toml"
    path.write_bytes("\ufeffnum_uavs = 3\n".encode())
    assert read_toml(path) == {"num_uavs": 3}


def test_the_seed_range_prints_as_an_integer(tmp_path, capsys):
    assert greedy_run(tmp_path / "o", "--set", "seed=-1") == 2
    one_line_error(capsys, "9223372036854775807")


def test_train_rl_help_lists_keys_as_set_takes_them():
    proc = subprocess.run([sys.executable, "-m", "rl.cli", "--help"], capture_output=True,
                          text=True, timeout=120, cwd=ROOT)
    assert "heuristics.namas_radius =" in proc.stdout and "  namas_radius =" not in proc.stdout


def test_a_write_that_fails_names_the_file(tmp_path):
    """A file-size limit (EFBIG, "File too large") while writing the results."""
    code = ("import resource, sys\n"
            "resource.setrlimit(resource.RLIMIT_FSIZE, (200, 200))\n"
            "from rl.cli import main\n"
            f"sys.exit(main(['--algo', 'greedy', *{SMALL!r}, '--eval-episodes', '2',"
            f" '--no-progress', '--out', {str(tmp_path / 'o')!r}]))\n")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=120, cwd=ROOT)
    assert proc.returncode == 2 and proc.stderr.count("\n") == 1, proc.stderr
    assert str(tmp_path) in proc.stderr and "too large" in proc.stderr.lower()


def test_the_stop_line_counts_the_runs_that_run():
    from compare.seeds.pool import stopping_line

    assert "the 2 running runs" in stopping_line(running=4, workers=2)
    assert "the 1 running run " in stopping_line(running=1, workers=2)


def test_a_symlinked_sweep_cell_is_named_and_left_alone(tmp_path):
    exp = tmp_path / "exp.toml"
    exp.write_text('title = "t"\nfigure = "aoi_vs"\nx = "num_uavs"\nmethods = ["greedy"]\n'
                   'seeds = [0]\n[set]\nnum_sensors = 4\nepisode_slots = 4\n[grid]\n'
                   'num_uavs = [2]\n[budget]\neval_episodes = 2\n')
    out = tmp_path / "out"
    argv = [sys.executable, "-m", "compare.engine", str(exp), "--out", str(out), "--workers", "1"]
    assert subprocess.run(argv, capture_output=True, timeout=300, cwd=ROOT).returncode == 0
    cell = next(p for p in (out / "cells").iterdir() if not p.name.startswith("."))
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    (elsewhere / "keep.txt").write_text("x")
    os.rename(cell, tmp_path / "moved")
    cell.symlink_to(elsewhere)
    proc = subprocess.run(argv, capture_output=True, text=True, timeout=300, cwd=ROOT)
    assert proc.returncode == 2 and proc.stderr.count("\n") == 1, proc.stderr
    assert str(cell) in proc.stderr and "symbolic link" in proc.stderr
    assert (elsewhere / "keep.txt").is_file()


def test_an_interrupt_that_compiled_code_wraps_is_still_an_interrupt(capsys):
    """Ctrl-C inside a numba call can surface as SystemError ('returned a result with an
    exception set') with the KeyboardInterrupt as its context (a fault hunt: SIGTERM during
    the auction at I = 3,000 gave a traceback and exit 1): one line, exit 130; a SystemError
    of any other cause is not swallowed."""
    from mfg.runs.commandline import run_command

    def chained_interrupt(argv):
        try:
            raise KeyboardInterrupt
        except KeyboardInterrupt:
            raise SystemError("returned a result with an exception set")  # noqa: B904

    def other_error(argv):
        raise SystemError("something else")

    assert run_command(chained_interrupt, "train-rl", []) == 130
    one_line_error(capsys, "train-rl: interrupted")
    with pytest.raises(SystemError):
        run_command(other_error, "train-rl", [])

