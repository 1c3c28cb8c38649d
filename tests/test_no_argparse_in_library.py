"""``argparse`` lives in the CLI modules only (issue 38): no library module of mfg/, rl/ or
compare/ imports it or takes an ``argparse.Namespace`` parameter; library functions take typed
arguments (e.g. :class:`mfg.solution_file.SolutionOptions`, :class:`rl.train_run.TrainOptions`),
which the CLI module builds from its parsed command line."""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("mfg", "rl", "compare")
CLI_NAMES = ("cli", "entry", "commandline")  # mfg/runs/commandline.py: the argparse home
CLI_SUFFIX = "_cli"  # a subcommand's own module in a subpackage (compare/pages/report_cli.py)
# library modules allowed to parse or take a Namespace anyway: none (the records' command,
# python -m compare.simulations, parses in compare/evaluation/simulations_cli.py)
COMPARE_OFFENDERS: set[str] = set()


def argparse_uses(path: Path) -> list[str]:
    """Where the module imports argparse or annotates a parameter with a Namespace."""
    found = []
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import) and any(a.name == "argparse" for a in node.names):
            found.append(f"line {node.lineno}: import argparse")
        if isinstance(node, ast.ImportFrom) and node.module == "argparse":
            found.append(f"line {node.lineno}: from argparse import")
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
            args = [*node.args.posonlyargs, *node.args.args, *node.args.kwonlyargs]
            found += [f"line {node.lineno}: {node.name}({a.arg}: Namespace)" for a in args
                      if a.annotation is not None and "Namespace" in ast.unparse(a.annotation)]
    return found


def library_modules() -> list[Path]:
    return [p for pkg in PACKAGES for p in sorted((ROOT / pkg).rglob("*.py"))
            if p.stem not in CLI_NAMES and not p.stem.endswith(CLI_SUFFIX)]


def test_no_library_module_imports_argparse_or_takes_a_namespace():
    offenders = {p.relative_to(ROOT).as_posix(): uses for p in library_modules()
                 if (uses := argparse_uses(p))}
    assert {k: v for k, v in offenders.items() if k not in COMPARE_OFFENDERS} == {}
    stale = sorted(COMPARE_OFFENDERS - set(offenders))  # fixed: take it off the list
    assert stale == []


def test_the_scan_sees_an_import_and_a_namespace_parameter(tmp_path):
    bad = tmp_path / "bad.py"
    bad.write_text("from argparse import Namespace\n\ndef f(x, args: Namespace) -> None:\n"
                   "    pass\n", encoding="utf-8")
    assert argparse_uses(bad) == ["line 1: from argparse import", "line 3: f(args: Namespace)"]
