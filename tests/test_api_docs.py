"""The documentation site (the guides, the reference pages, the reports and the API reference
from the docstrings) builds with warnings as errors, dead links and anchors included, and the
API reference covers every module (mkdocs + mkdocstrings, ``mkdocs.yml``); every public
function and method of ``rl/`` and ``compare/`` has a docstring (issue 13, point 6)."""

import ast
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("mfg", "rl", "compare")


def modules(package: str) -> list[str]:
    """Every module of a package by its dotted name, from the files on disk."""
    out = []
    for path in sorted((ROOT / package).rglob("*.py")):
        parts = path.relative_to(ROOT).with_suffix("").parts
        out.append(".".join(parts[:-1] if parts[-1] == "__init__" else parts))
    return out


def undocumented(path: Path) -> list[str]:
    """Public functions and methods (of public classes) in ``path`` without a docstring."""
    def walk(body):
        for node in body:
            if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
                if not node.name.startswith("_") and ast.get_docstring(node) is None:
                    yield f"{path.relative_to(ROOT)}:{node.lineno} {node.name}"
            elif isinstance(node, ast.ClassDef) and not node.name.startswith("_"):
                yield from walk(node.body)
    return list(walk(ast.parse(path.read_text(encoding="utf-8")).body))


def test_the_api_reference_builds_strictly_and_lists_every_module(tmp_path):
    site = tmp_path / "site"
    proc = subprocess.run([sys.executable, "-m", "mkdocs", "build", "--strict", "--site-dir",
                           str(site)], cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "WARNING" not in proc.stderr
    for package in PACKAGES:
        page = (site / "api" / package / "index.html").read_text(encoding="utf-8")
        anchors = set(re.findall(r'id="([\w.]+)"', page))
        missing = [m for m in modules(package) if m not in anchors]
        assert not missing, f"modules missing from the API reference: {missing}"
    for guide in ("tutorial", "model", "mfg", "rl", "glossary", "commands", "architecture"):
        assert (site / guide / "index.html").is_file(), guide


@pytest.mark.parametrize("package", ["rl", "compare"])
def test_every_public_function_has_a_docstring(package):
    missing = [name for path in sorted((ROOT / package).rglob("*.py"))
               for name in undocumented(path)]
    assert not missing, "public functions without a docstring:\n" + "\n".join(missing)
