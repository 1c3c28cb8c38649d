"""The README's quick start can be run again and again as written (issue 11, row 10)."""

import shlex
from pathlib import Path

from mfg.cli import main as solve_main

README = Path(__file__).resolve().parents[1] / "README.md"


def quick_start_solve() -> list[str]:
    """The arguments of the quick start's solve-mfg command, exactly as the README gives it."""
    text = README.read_text(encoding="utf-8")
    section = text.split("## Quick start", 1)[1].split("\n## ", 1)[0]
    lines = [ln.strip() for ln in section.splitlines() if ln.startswith("    ")]
    command = next(ln for ln in lines if "solve-mfg" in ln)
    step = next(part for part in command.split("&&") if "solve-mfg" in part)
    argv = shlex.split(step)
    assert argv[0] == ".venv/bin/solve-mfg"
    return argv[1:]


def test_the_quick_start_runs_twice(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    argv = quick_start_solve()
    assert solve_main(argv) == 0
    first = sorted(p.name for p in (tmp_path / "results" / "mfg").iterdir())
    assert solve_main(argv) == 0, capsys.readouterr().err  # the second run too
    assert sorted(p.name for p in (tmp_path / "results" / "mfg").iterdir()) == first
    assert sorted(p.name for p in tmp_path.iterdir()) == ["results"]
    assert sorted(p.name for p in (tmp_path / "results").iterdir()) == ["mfg"]
