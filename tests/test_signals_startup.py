"""Signals from the first instruction to the last (issue 36, rows 5 and 6): a Ctrl-C or SIGTERM
while the command is still importing its libraries is one line and exit 130, one that comes
once the results folder is in place leaves exit code 0, and --version answers without
loading the command."""

import os
import signal
import subprocess
import sys
import time

import pytest

from mfg.runs import startup
from mfg.runs.commandline import run_command
from mfg.runs.results import MARKER, results_dir
from tests.tiny_runs import SMALL


def _script(entry: str, *args: str) -> list[str]:
    """The console script ``entry`` (``compare.entry:mfaoi_compare``) as pip installs it."""
    module, func = entry.split(":")
    return [sys.executable, "-c", f"import sys; from {module} import {func};"
            f" sys.exit({func}())", *args]


def _catches(pid: int, signum: int) -> bool:
    """Whether process ``pid`` has a handler for ``signum`` (its SigCgt mask)."""
    try:
        with open(f"/proc/{pid}/status", encoding="ascii") as f:
            mask = next(int(line.split()[1], 16) for line in f if line.startswith("SigCgt"))
    except (OSError, StopIteration):
        return False
    return bool(mask >> (signum - 1) & 1)


@pytest.mark.skipif(not os.path.exists("/proc/self/status"), reason="needs /proc")
@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM])
def test_a_signal_during_the_imports_is_one_line_and_exit_130(signum):
    # evaluate-mfg --help loads numpy, torch, scipy and matplotlib: seconds of imports
    proc = subprocess.Popen(_script("compare.entry:mfaoi_compare", "evaluate-mfg", "--help"),
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 30
    while not _catches(proc.pid, signal.SIGTERM) and time.monotonic() < deadline:
        time.sleep(0.005)  # until launch() has put its handlers in (its first instruction)
    proc.send_signal(signum)
    out, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, (proc.returncode, err)
    assert err == "mfaoi-compare: interrupted\n" and out == ""


def test_version_answers_without_loading_the_command():
    code = ("import sys; from mfg.runs.startup import launch; code = launch('mfaoi-compare',"
            " 'compare.cli', ['--version']); print(sorted(m for m in ('numpy', 'torch',"
            " 'compare.cli') if m in sys.modules)); sys.exit(code)")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=60)
    assert done.returncode == 0, done.stderr
    assert done.stdout.startswith("mfaoi-compare (mfaoi ") and done.stdout.endswith("\n[]\n")


def test_a_signal_after_a_finished_run_keeps_exit_code_0(tmp_path):
    # a SIGTERM as the interpreter shuts down, after the command returned: exit 0, not -15
    code = ("import os, signal, sys; from rl.entry import train_rl; code = train_rl();"
            " os.kill(os.getpid(), signal.SIGTERM); os.kill(os.getpid(), signal.SIGINT);"
            " sys.exit(code)")
    out = tmp_path / "run"
    done = subprocess.run([sys.executable, "-c", code, "--algo", "greedy", *SMALL,
                           "--eval-episodes", "2", "--no-progress", "--out", str(out)],
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, (done.returncode, done.stderr)
    assert (out / MARKER).is_file() and done.stderr == ""


def test_a_signal_seen_once_the_folder_is_installed_gives_exit_0(tmp_path, capsys):
    def main(argv):
        with results_dir(tmp_path / "x", config={}, seed=0) as stage:
            (stage / "result.txt").write_text("done\n")
        signal.raise_signal(signal.SIGINT)  # seen after the folder was put in place
        return 0  # pragma: no cover

    assert run_command(main, "prog", []) == 0
    assert (tmp_path / "x" / "result.txt").read_text() == "done\n"
    assert capsys.readouterr().err == ""
    assert startup.finished() is not None


def test_a_signal_before_the_folder_is_installed_gives_exit_130(tmp_path, capsys):
    def main(argv):
        with results_dir(tmp_path / "x", config={}, seed=0):
            signal.raise_signal(signal.SIGTERM)
        return 0  # pragma: no cover

    assert run_command(main, "prog", []) == 130
    assert not (tmp_path / "x").exists()
    assert capsys.readouterr().err == "prog: interrupted\n"
