"""The README's Python example runs as written and prints what the README says it prints."""

import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def fenced(text: str, language: str) -> list[str]:
    """The bodies of the fenced blocks of ``text`` opened with ```language."""
    blocks, body, inside = [], [], False
    for line in text.splitlines():
        if not inside and line.strip() == f"```{language}":
            inside, body = True, []
        elif inside and line.strip() == "```":
            blocks.append("\n".join(body) + "\n")
            inside = False
        elif inside:
            body.append(line)
    return blocks


def test_the_readme_example_prints_its_stated_output(tmp_path):
    section = (ROOT / "README.md").read_text(encoding="utf-8").split("## From Python", 1)[1]
    section = section.split("\n## ", 1)[0]
    [code], [expected] = fenced(section, "python"), fenced(section, "text")
    assert len(code.splitlines()) <= 12  # "a ten-line example"
    proc = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, capture_output=True,
                          text=True, timeout=300,
                          env={**os.environ, "PYTHONPATH": str(ROOT)})
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert proc.stdout == expected
    assert list(tmp_path.iterdir()) == []  # it writes nothing


def test_ci_runs_exactly_the_readmes_test_command():
    section = (ROOT / "README.md").read_text(encoding="utf-8").split("## Quick start", 1)[1]
    commands = [ln.strip() for ln in section.split("\n## ", 1)[0].splitlines()
                if ln.startswith("    ") and "pytest" in ln]
    ci = [ln for ln in (ROOT / ".ci" / "run").read_text(encoding="utf-8").splitlines()
          if ln and not ln.startswith("#")]
    assert len(commands) == 1 and commands[0] == ci[-1]
