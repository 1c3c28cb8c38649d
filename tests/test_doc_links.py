"""Every relative link of the README and of docs/ points at a file of the repository, and every
``#anchor`` at a heading of its page (GitHub's anchors: lower case, punctuation dropped, spaces
as hyphens), so a reader never meets a dead link."""

import re
import subprocess
from pathlib import Path
from urllib.parse import unquote

import pytest

ROOT = Path(__file__).resolve().parents[1]
LINK = re.compile(r"(?<!\\)\[[^\]]*\]\(([^)\s]+)(?:\s+\"[^\"]*\")?\)")
FENCE = re.compile(r"^(```|~~~).*?^\1", re.S | re.M)
HEADING = re.compile(r"^#{1,6}\s+(.*?)\s*#*\s*$", re.M)
EXPLICIT_ANCHOR = re.compile(r'<a\s+(?:id|name)="([^"]+)"')


def pages() -> list[Path]:
    """The README and every Markdown page under docs/ (the generated API pages included)."""
    return [ROOT / "README.md", *sorted((ROOT / "docs").rglob("*.md"))]


def without_code(text: str) -> str:
    """The text with fenced blocks, indented code blocks and inline code removed."""
    text = FENCE.sub("", text)
    text = "\n".join(ln for ln in text.splitlines() if not ln.startswith("    "))
    return re.sub(r"`[^`\n]*`", "", text)


def slug(heading: str) -> str:
    """GitHub's anchor of a heading: markup dropped, lower case, punctuation removed, spaces
    to hyphens."""
    text = re.sub(r"`([^`]*)`", r"\1", heading)
    text = re.sub(r"\[([^\]]*)\]\([^)]*\)", r"\1", text)
    text = text.replace("*", "").strip().lower()
    text = re.sub(r"[^\w\- ]", "", text)
    return text.replace(" ", "-")


def anchors(page: Path) -> set[str]:
    """The anchors of a page's headings (repeated headings numbered as GitHub does) and its
    explicit ``<a id>`` anchors."""
    text = FENCE.sub("", page.read_text(encoding="utf-8"))
    seen: dict[str, int] = {}
    out = set(EXPLICIT_ANCHOR.findall(text))
    for heading in HEADING.findall(text):
        base = slug(heading)
        n = seen.get(base, 0)
        out.add(base if n == 0 else f"{base}-{n}")
        seen[base] = n + 1
    return out


def links(page: Path) -> list[str]:
    """The relative links of a page (web addresses and mail links left out)."""
    return [target for target in LINK.findall(without_code(page.read_text(encoding="utf-8")))
            if not re.match(r"^[a-z][a-z0-9+.-]*:", target)]


def broken(page: Path) -> list[str]:
    """The links of ``page`` that lead nowhere, with the reason."""
    out = []
    for target in links(page):
        path, _, anchor = target.partition("#")
        dest = (page.parent / unquote(path)).resolve() if path else page
        if not dest.exists():
            out.append(f"{target}: no such file")
        elif not dest.is_relative_to(ROOT):
            out.append(f"{target}: outside the repository")
        elif anchor and dest.suffix == ".md" and anchor not in anchors(dest):
            out.append(f"{target}: no heading with the anchor #{anchor} in {dest.name}")
    return out


def test_the_slugs_follow_github():
    assert slug("What is safe") == "what-is-safe"
    assert slug("4b. Polling as an assignment (`solver.polling = \"matching\"`)") == (
        "4b-polling-as-an-assignment-solverpolling--matching")
    assert slug("Announce rounds at the paper's scale") == "announce-rounds-at-the-papers-scale"


@pytest.mark.parametrize("page", pages(), ids=lambda p: str(p.relative_to(ROOT)))
def test_every_relative_link_leads_somewhere(page):
    assert not broken(page), f"{page.relative_to(ROOT)}:\n" + "\n".join(broken(page))


def test_no_file_names_a_model_page_outside_the_repository():
    """The model is docs/model.md; no tracked file points a user at a model file or a folder
    outside the repository, which a clone does not have."""
    outside = ("MODEL" + ".md", "shared" + "/MODEL")
    tracked = subprocess.run(["git", "ls-files"], cwd=ROOT, capture_output=True, text=True,
                             check=True).stdout.split()
    hits = [name for name in tracked if (ROOT / name).is_file()
            and any(s in (ROOT / name).read_text(encoding="utf-8", errors="replace")
                    for s in outside)]
    assert not hits, hits
