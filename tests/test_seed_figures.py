"""``mfaoi-compare figures``: Fig. 3a, 3b and 4 over training seeds from seeds folders. Two tiny
folders that differ only in I draw Fig. 3a (IQM and CI of every method at both I, as
compare.stats computes them) and Fig. 4, and skip Fig. 3b with its reason; folders whose other
settings differ are not paired; a malformed or foreign folder is one line, nothing written."""

from __future__ import annotations

import csv
import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from compare.cli import main
from compare.pages.claims import Sample
from compare.pages.families import families
from compare.pages.seed_figures import SWEEPS, sweep_page
from compare.seeds.table import read_table
from compare.stats import iqm_interval

PLAN = """
title = "tiny figures check, I = {uavs}"
methods = ["rstd", "greedy", "mfhppo"]
seeds = [0, 1]
eval_seed = 0
[set]
num_uavs = {uavs}
num_sensors = 6
episode_slots = 8
[budget]
train_episodes = 16
eval_episodes = 2
"""
METHODS = ("rstd", "greedy", "mfhppo")


def read_csv(path: Path) -> list[dict[str, str]]:
    return list(csv.DictReader(path.read_text(encoding="utf-8").splitlines()))


@pytest.fixture(scope="module")
def folders(tmp_path_factory) -> dict[int, Path]:
    root = tmp_path_factory.mktemp("figures")
    out = {}
    for uavs in (2, 3):
        plan = root / f"tiny{uavs}.toml"
        plan.write_text(PLAN.format(uavs=uavs), encoding="utf-8")
        out[uavs] = root / f"uavs{uavs}"
        assert main(["seeds", str(plan), "--out", str(out[uavs])]) == 0
    return out


def test_figures_draw_fig3a_and_fig4_and_skip_fig3b(folders, tmp_path, capsys):
    capsys.readouterr()
    docs = tmp_path / "docs"
    a, b = str(folders[2]), str(folders[3])
    assert main(["figures", a, b, "--docs", str(docs)]) == 0
    printed = capsys.readouterr().out
    assert ("Fig. 3b not drawn: it needs folders at two or more values of J whose other"
            " settings are equal; the most the folders give is J = 6") in printed
    assert not list(docs.glob("seeds_fig3b_*"))
    rows = read_csv(docs / "seeds_fig3a_uavs.csv")
    assert {(r["method"], int(r["x"])) for r in rows} == {(m, x) for m in METHODS
                                                        for x in (2, 3)}
    for r in rows:
        scores = read_table(folders[int(r["x"])]).scores(r["method"])[:, 0]
        lo, q, hi = float(r["lo"]), float(r["iqm"]), float(r["hi"])
        assert lo <= q <= hi
        ours = iqm_interval(scores)  # the same bootstrap (seed 0) as the figure's
        assert (q, lo, hi) == pytest.approx((ours.value, ours.low, ours.high), rel=1e-5)
        assert int(r["runs"]) == 2
        assert int(r["episodes"]) == (16 if r["method"] == "mfhppo" else 0)
        floor = read_table(folders[int(r["x"])]).floor_mean  # the floor of that folder's episodes
        assert float(r["floor"]) == pytest.approx(floor, rel=1e-5) and float(r["floor"]) <= q
        assert float(r["iqm_over_floor"]) == pytest.approx(q / floor, rel=1e-4)
    page = (docs / "seeds_fig3a_uavs.md").read_text(encoding="utf-8")
    assert page.startswith("# Fig. 3a over training seeds: average AoI against the number of"
                           " UAVs I (J = 6)\n")
    assert f"Made by `mfaoi-compare figures {a} {b} --docs {docs}`" in page
    assert f"- `{a}`: tiny figures check, I = 2" in page and f"- `{b}`: tiny" in page
    assert "`mfhppo` 16 × 2" in page and "The paper trains for 3000 episodes" in page
    assert "Machine: " in page and "min of wall time" in page
    assert "](seeds_fig3a_uavs.png)" in page and "| method | I = 2 | I = 3 |" in page
    mfhppo = next(line for line in page.splitlines() if line.startswith("| MF-HPPO"))
    assert mfhppo.count("(2 × 16)") == 2 and "× floor" in mfhppo
    assert "| relaxation floor |" in page
    for name in ("seeds_fig3a_uavs", "seeds_fig4_training"):
        png = (docs / f"{name}.png").read_bytes()
        assert png.startswith(b"\x89PNG") and len(png) > 1000
    lines = read_csv(docs / "seeds_fig4_training.csv")
    assert [(r["method"], int(r["num_uavs"]), int(r["runs"])) for r in lines] == [
        ("mfhppo", 2, 2), ("mfhppo", 3, 2)]
    training = (docs / "seeds_fig4_training.md").read_text(encoding="utf-8")
    assert training.startswith("# Fig. 4 over training seeds")
    assert "| MF-HPPO (default), I = 3 (`mfhppo`) | 2 | 16 |" in training
    curve = read_table(folders[3]).results["mfhppo"]
    first = np.median([r["curve"][0][1] for r in curve.values()])  # 2 iterations: the first
    assert float(lines[1]["first10_median"]) == pytest.approx(first, rel=1e-5)


def test_without_docs_the_pages_are_printed_only(folders, tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    capsys.readouterr()
    assert main(["figures", str(folders[2]), str(folders[3])]) == 0
    captured = capsys.readouterr()
    printed = captured.out
    assert "# Fig. 3a over training seeds" in printed and "# Fig. 4 over" in printed
    assert "wrote " not in printed and ".png)" not in printed
    assert not list(tmp_path.iterdir())
    # ... and it says so, and where --out would write (issue 24)
    assert "no PNG written: pass --out DIR" in captured.err
    assert main(["figures", str(folders[2]), str(folders[3]), "--out", "figs"]) == 0
    assert (tmp_path / "figs" / "seeds_fig4_training.png").read_bytes()[:4] == b"\x89PNG"
    assert "no PNG written" not in capsys.readouterr().err


def test_out_never_replaces_a_users_file(folders, tmp_path, capsys, monkeypatch):
    """figures --out into a folder this tool did not write, holding a file a page would
    replace: one line, exit 2, the file kept; a folder it made carries the marker and takes
    the pages again."""
    monkeypatch.chdir(tmp_path)
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "seeds_fig4_training.md").write_text("my notes")
    capsys.readouterr()
    assert main(["figures", str(folders[2]), str(folders[3]), "--out", "mine"]) == 2
    err = capsys.readouterr().err
    assert "holds seeds_fig4_training.md, which this tool did not write" in err
    assert err.count("\n") == 1 and (mine / "seeds_fig4_training.md").read_text() == "my notes"
    assert sorted(p.name for p in mine.iterdir()) == ["seeds_fig4_training.md"]
    for _ in range(2):  # made here, then written again
        assert main(["figures", str(folders[2]), str(folders[3]), "--out", "figs"]) == 0
    assert (tmp_path / "figs" / ".mfaoi-results").is_file()


def _sample(source: str, uavs: int, sensors: int, method: str, context=()) -> Sample:
    return Sample(source, (("num_uavs", uavs), ("num_sensors", sensors)), method,
                  np.array([1.0, 2.0, 3.0]) / uavs, 0, context=context)


def test_runs_of_other_settings_are_not_paired():
    found = [_sample("a", 1, 100, "greedy", (("layout", "uniform"),)),
             _sample("b", 30, 100, "greedy", (("layout", "clustered"),))]
    assert sweep_page(SWEEPS[0], found).startswith("Fig. 3a not drawn")


def test_the_family_at_the_papers_setting_is_chosen_and_duplicates_dropped():
    found = [_sample("j50a", 1, 50, "greedy"), _sample("j50b", 5, 50, "greedy"),
             _sample("j50c", 9, 50, "greedy"), _sample("j100a", 1, 100, "greedy"),
             _sample("j100b", 30, 100, "greedy"), _sample("j100c", 30, 100, "greedy")]
    page = sweep_page(SWEEPS[0], found)
    assert page.fam.sources == ((1, "j100a"), (30, "j100b")) and page.fam.dropped == ("j100c",)
    assert len(families(found, "num_uavs")) == 2


def test_a_malformed_or_foreign_folder_is_one_line_and_writes_nothing(folders, tmp_path,
                                                                       capsys):
    copy = tmp_path / "copy"
    shutil.copytree(folders[2], copy)
    result = copy / "cells" / "mfhppo__episodes=16__seed=0" / "result.json"
    data = json.loads(result.read_text(encoding="utf-8"))
    data["avg_aoi_mean"] = None
    result.write_text(json.dumps(data), encoding="utf-8")
    foreign = tmp_path / "foreign"
    foreign.mkdir()
    docs = tmp_path / "docs"
    capsys.readouterr()
    for bad, message in ((copy, "is malformed"), (foreign, "not a folder of mfaoi-compare")):
        assert main(["figures", str(folders[3]), str(bad), "--docs", str(docs)]) == 2
        captured = capsys.readouterr()
        assert message in captured.err and captured.err.count("\n") == 1
        assert captured.out == ""
    assert not docs.exists()
