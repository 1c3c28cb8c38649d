"""docs/architecture.md matches the code: every file, folder and ``module.name`` its "What is
where" and "Where to change what" sections name exists (a bare ``name.py`` in a package's
bullet is a module of that package), and compare/'s layout keeps its floors (issue 38): at most
10 modules at its top level, no file-name prefix shared by three modules of one folder."""

from __future__ import annotations

import re
from collections import Counter
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PAGE = ROOT / "docs" / "architecture.md"
TOP_DIRS = ("mfg", "rl", "compare", "experiments", "docs", "benchmarks", "tests")
PLACEHOLDERS = ("NAME", "*")  # `rl/NAME.py`, `experiments/seeds/*.toml`: a pattern, not a file


def named() -> list[str]:
    return re.findall(r"`([^`\s]+)`", PAGE.read_text(encoding="utf-8"))


def resolves(token: str) -> bool:
    """A path that exists, or ``path/module.attr`` whose module defines ``attr``."""
    if (ROOT / token.rstrip("/")).exists():
        return True
    module, _, attr = token.partition(".")
    source = ROOT / f"{module}.py"
    if not source.is_file() or not attr:
        return False
    first = attr.split(".")[0]
    return re.search(rf"^\s*(def|class)\s+{first}\b|^{first}\s*[:=]",
                     source.read_text(encoding="utf-8"), re.M) is not None


def test_every_path_and_module_attribute_the_page_names_exists():
    paths = [t for t in named() if t.split("/")[0] in TOP_DIRS and "/" in t
             and not any(p in t for p in PLACEHOLDERS)]
    assert len(paths) > 40  # the page names its files
    assert [t for t in paths if not resolves(t)] == []


def test_every_bare_module_of_a_package_bullet_exists():
    text = PAGE.read_text(encoding="utf-8")
    missing = []
    for package, body in re.findall(r"^ *- `([a-z_/]+)/` — (.*?)(?=^ *- `|^#|\Z)", text,
                                    re.M | re.S):
        for module in re.findall(r"`([a-z_]+\.py)`", body):
            if not list((ROOT / package).rglob(module)):
                missing.append(f"{package}/{module}")
    assert missing == []


def test_compare_top_level_and_prefixes():
    compare = ROOT / "compare"
    top = sorted(p.name for p in compare.glob("*.py"))
    assert len(top) <= 10, top
    for folder in [compare, *[d for d in compare.rglob("*") if d.is_dir()
                              and (d / "__init__.py").is_file()]]:
        # every module counts, a bare name too (density.py shares density_cli.py's prefix)
        stems = [p.stem for p in folder.glob("*.py") if not p.stem.startswith("__")]
        shared = {k: n for k, n in Counter(s.split("_")[0] for s in stems).items() if n >= 3}
        assert shared == {}, (folder, shared)
