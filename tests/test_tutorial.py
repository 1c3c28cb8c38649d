"""docs/tutorial.md runs as written: every fenced ``bash`` command of the page, in order, in a
fresh folder that sees the repository's experiments and committed records (issue 37)."""

import shlex
from pathlib import Path

import pytest

from compare.cli import main as compare_main
from compare.engine.cli import main as sweep_main
from mfg.cli import main as solve_main
from rl.cli import main as train_main

ROOT = Path(__file__).resolve().parents[1]
TUTORIAL = ROOT / "docs" / "tutorial.md"
COMMANDS = {".venv/bin/solve-mfg": solve_main, ".venv/bin/train-rl": train_main,
            ".venv/bin/mfaoi-compare": compare_main, ".venv/bin/mfaoi-sweep": sweep_main}


def tutorial_commands() -> list[list[str]]:
    """The argv of every command in the page's fenced bash blocks, in order."""
    out, inside = [], False
    for line in TUTORIAL.read_text(encoding="utf-8").splitlines():
        if line.strip() == "```bash":
            inside = True
        elif line.strip() == "```":
            inside = False
        elif inside and line.strip():
            out.append(shlex.split(line))
    return out


def test_the_tutorial_has_its_steps():
    programs = [argv[0] for argv in tutorial_commands()]
    assert set(programs) == set(COMMANDS), programs  # solve, train, compare and sweep
    assert len(programs) >= 6


def test_every_tutorial_command_runs_in_order(tmp_path, monkeypatch, capsys):
    for shared in ("experiments", "docs"):  # what a clone has beside results/
        (tmp_path / shared).symlink_to(ROOT / shared, target_is_directory=True)
    monkeypatch.chdir(tmp_path)
    for argv in tutorial_commands():
        rc = COMMANDS[argv[0]](argv[1:])
        captured = capsys.readouterr()
        assert rc in (0, None), f"{shlex.join(argv)} exited {rc}:\n{captured.err[-2000:]}"
        out = [a for a in argv if a.startswith("results/")]
        assert all((tmp_path / a).is_dir() for a in out), f"{shlex.join(argv)} wrote no {out}"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["docs", "experiments", "results"]
    assert sorted(p.name for p in (tmp_path / "results").iterdir()) == ["tutorial"]


@pytest.mark.parametrize("argv", tutorial_commands(), ids=lambda a: a[0].rsplit("/", 1)[-1])
def test_every_output_lies_under_results_tutorial(argv):
    outs = [argv[i + 1] for i, a in enumerate(argv) if a == "--out"]
    assert all(o.startswith("results/tutorial/") for o in outs)
    assert "--docs" not in argv  # the tutorial never rewrites the committed pages
