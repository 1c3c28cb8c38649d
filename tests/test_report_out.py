"""mfaoi-compare report writes into a results folder by default; the committed pages in
docs/reports/ are rewritten only with --docs (issue 11, row 7)."""

import pytest

from compare.cli import main

MINI = """
title = "Mini"
figure = "aoi_vs"
x = "num_uavs"
methods = ["rstd"]
seeds = [0]
[set]
num_sensors = 4
episode_slots = 4
[grid]
num_uavs = [2]
"""


@pytest.fixture
def checkout(tmp_path, monkeypatch):
    """A working folder with committed pages in docs/reports/ and one experiment."""
    (tmp_path / "docs" / "reports").mkdir(parents=True)
    (tmp_path / "docs" / "reports" / "README.md").write_text("committed index\n")
    (tmp_path / "experiments").mkdir()
    (tmp_path / "experiments" / "mini.toml").write_text(MINI)
    monkeypatch.chdir(tmp_path)
    return tmp_path


def test_default_out_leaves_docs_alone(checkout):
    assert main(["report", "--budget", "tiny", "--runs", "runs"]) == 0
    assert (checkout / "docs" / "reports" / "README.md").read_text() == "committed index\n"
    assert sorted(p.name for p in (checkout / "docs" / "reports").iterdir()) == ["README.md"]
    assert (checkout / "results" / "reports" / "mini.md").is_file()
    index = (checkout / "results" / "reports" / "README.md").read_text()
    assert "[Mini](mini.md)" in index
    # --docs is the explicit way to regenerate the committed pages (from the finished cells)
    assert main(["report", "--budget", "tiny", "--runs", "runs", "--no-run", "--docs"]) == 0
    docs_index = (checkout / "docs" / "reports" / "README.md").read_text()
    assert "[Mini](mini.md)" in docs_index and "--docs" in docs_index


@pytest.mark.parametrize("args, fragment", [
    (["--out", "docs/reports"], "pass --docs"),
    (["--out", "docs/reports/sub"], "pass --docs"),
    (["--out", "."], "working folder"),
    (["--out", ""], "--out is empty"),
    (["--docs", "--out", "elsewhere"], "drop --out"),
])
def test_docs_only_with_the_flag(checkout, capsys, args, fragment):
    before = sorted(str(p) for p in checkout.rglob("*"))
    assert main(["report", "--budget", "tiny", "--runs", "runs", *args]) == 2
    err = capsys.readouterr().err
    assert fragment in err and err.count("\n") == 1, err
    assert sorted(str(p) for p in checkout.rglob("*")) == before
    assert (checkout / "docs" / "reports" / "README.md").read_text() == "committed index\n"


def test_default_budget_runs_a_one_seed_file(checkout, capsys):
    """The default budget (small: two seeds) on a file that lists one seed runs that seed
    instead of refusing an option the user never gave (issue 24, item 1)."""
    assert main(["report", "--runs", "runs", "--no-run", "--out", "pages"]) == 0
    assert "0 of 1 cells finished" in (checkout / "pages" / "mini.md").read_text()
    assert main(["report", "--runs", "runs", "--out", "pages"]) == 0
    page = (checkout / "pages" / "mini.md").read_text()
    assert "seeds 0;" in page and "1 of 1 cells finished" in page
    # an explicit --seeds beyond the file's is still refused, naming the range
    assert main(["report", "--runs", "runs", "--out", "pages", "--seeds", "2"]) == 2
    assert "allowed [1, 1]" in capsys.readouterr().err
