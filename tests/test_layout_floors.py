"""The layout's floors (docs/architecture.md): imports flow ``mfg`` <- ``rl`` <- ``compare``
(the solver never imports the learners or the comparisons, the learners never the
comparisons), no import circle between the project's modules, no module over 450 lines (every
import counts, at the top of a module, inside a function or under ``TYPE_CHECKING``); and the
backend of every pipeline chosen in one function (issue 38)."""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
FLOORS = {"mfg": 0, "rl": 1, "compare": 2}  # a package imports only from its floor or below
MAX_LINES = 450


def module_files() -> dict[str, Path]:
    """Every module of the three packages by its dotted name."""
    out = {}
    for package in FLOORS:
        for path in sorted((ROOT / package).rglob("*.py")):
            parts = path.relative_to(ROOT).with_suffix("").parts
            out[".".join(parts[:-1] if parts[-1] == "__init__" else parts)] = path
    return out


def imported(path: Path, name: str, known: dict[str, Path]) -> set[str]:
    """The project modules that ``path`` (module ``name``) imports, wherever the import is."""
    found = set()
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            found |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:  # relative: from the module's own package up
                up = package.split(".")[: len(package.split(".")) - node.level + 1]
                base = ".".join([*up, base] if base else up)
            found.add(base)
            found |= {f"{base}.{a.name}" for a in node.names}
    return {m for m in found if m in known and m != name}


def graph() -> dict[str, set[str]]:
    known = module_files()
    return {name: imported(path, name, known) for name, path in known.items()}


def circles(edges: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan's algorithm)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in sorted(edges[v]):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                found.append(sorted(component))

    for v in sorted(edges):
        if v not in index:
            visit(v)
    return found


def test_imports_flow_mfg_rl_compare():
    upward = [f"{a} imports {b}" for a, targets in graph().items() for b in sorted(targets)
              if FLOORS[b.split(".")[0]] > FLOORS[a.split(".")[0]]]
    assert upward == []


def test_no_import_circle():
    assert circles(graph()) == []


def test_the_circle_finder_sees_a_circle_under_type_checking(tmp_path):
    """A circle tied by an annotation-only import counts too (what mfg/polling_models.py and
    mfg/solver_config.py once were)."""
    pkg = tmp_path / "mfg"
    pkg.mkdir()
    (pkg / "__init__.py").write_text("")
    (pkg / "a.py").write_text("from mfg.b import B\n")
    (pkg / "b.py").write_text("from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n"
                              "    from mfg.a import A\nB = 1\n")
    known = {"mfg": pkg / "__init__.py", "mfg.a": pkg / "a.py", "mfg.b": pkg / "b.py"}
    edges = {name: imported(path, name, known) for name, path in known.items()}
    assert circles(edges) == [["mfg.a", "mfg.b"]]


def test_no_module_over_450_lines():
    long = {name: n for name, path in module_files().items()
            if (n := len(path.read_text(encoding="utf-8").splitlines())) > MAX_LINES}
    assert long == {}


BACKEND_MAKERS = ("local_backend", "inline_backend", "ray_backend")


def calls(path: Path) -> set[str]:
    """The names of the functions ``path`` calls (plain or as an attribute)."""
    tree = ast.parse(path.read_text(encoding="utf-8"))
    return {node.func.id if isinstance(node.func, ast.Name) else node.func.attr
            for node in ast.walk(tree) if isinstance(node, ast.Call)
            and isinstance(node.func, ast.Name | ast.Attribute)}


def test_the_backend_is_chosen_in_one_function():
    """Every pipeline that builds a backend hands it to compare.engine.schedule.dispatch,
    the one function that picks one by its name; dispatch refuses a name it does not know."""
    import pytest

    from compare.engine.schedule import BACKENDS, dispatch, inline_backend
    from mfg.runs.config import UserInputError

    builders = {name: path for name, path in module_files().items()
                if name != "compare.engine.schedule" and calls(path) & set(BACKEND_MAKERS)}
    assert len(builders) >= 4  # the sweep, the seeds plans, certify, the shards
    assert {n: p for n, p in builders.items() if "dispatch" not in calls(p)} == {}
    assert [n for n, p in module_files().items()
            if "def dispatch(" in p.read_text(encoding="utf-8")] == ["compare.engine.schedule"]
    done: list[tuple[int, int]] = []
    here = {"local": lambda: (inline_backend(lambda t: t * t), lambda t, fut: fut.result()),
            "ray": lambda: pytest.fail("the local backend was asked for")}
    dispatch("local", [2, 3], here, lambda t, out: done.append((t, out)) or True)
    assert sorted(done) == [(2, 4), (3, 9)] and set(here) == set(BACKENDS)
    with pytest.raises(UserInputError, match="backend = 'slurm' is not allowed"):
        dispatch("slurm", [1], here, lambda t, out: True)
