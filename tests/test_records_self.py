"""Records checked against themselves (issue 36, rows 7 and 8): a seeds record whose
avg_aoi_mean is not the mean of its own avg_aoi list, or that holds a negative age, and a
result.json that is a FIFO or a link to a device, are refused by every reader (seeds, claims,
figures) in one line naming the file, instead of trusted or counted as missing."""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path

import pytest

from compare.cli import main
from tests.test_seeds_provenance import PLAN, _cell


@pytest.fixture(scope="module")
def made(tmp_path_factory) -> tuple[Path, Path]:
    root = tmp_path_factory.mktemp("records")
    plan = root / "plan.toml"
    plan.write_text(PLAN.format(episodes=2), encoding="utf-8")
    folder = root / "out"
    assert main(["seeds", str(plan), "--out", str(folder), "--no-progress"]) == 0
    return plan, folder


def _refused_everywhere(plan: Path, folder: Path, tmp_path: Path, capsys, word: str) -> None:
    for argv in (["seeds", str(plan), "--out", str(folder)], ["claims", str(folder)],
                 ["figures", str(folder), "--docs", str(tmp_path / "docs")]):
        capsys.readouterr()
        assert main([*argv, "--no-progress"]) == 2, argv
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and "result.json" in err and word in err, (argv, err)
        assert "Traceback" not in err
    assert not (tmp_path / "docs").exists()


def _edited(made, tmp_path, edit) -> Path:
    plan, folder = made
    copy = tmp_path / "copy"
    shutil.copytree(folder, copy)
    result = _cell(copy, "greedy", 1) / "result.json"
    record = json.loads(result.read_text())
    edit(record)
    result.write_text(json.dumps(record))
    return copy


def test_a_mean_that_is_not_its_lists_is_refused(made, tmp_path, capsys):
    copy = _edited(made, tmp_path, lambda r: r.update(avg_aoi_mean=r["avg_aoi_mean"] - 1.0))
    _refused_everywhere(made[0], copy, tmp_path, capsys, "is not the mean of its avg_aoi")


def test_a_negative_age_is_refused(made, tmp_path, capsys):
    def edit(r):
        r["avg_aoi"][0] = -1e308
        r["avg_aoi_mean"] = sum(r["avg_aoi"]) / len(r["avg_aoi"])

    copy = _edited(made, tmp_path, edit)
    _refused_everywhere(made[0], copy, tmp_path, capsys, "negative age")


def test_the_records_as_written_agree_with_themselves(made, tmp_path, capsys):
    plan, folder = made
    assert main(["claims", str(folder), "--no-progress"]) == 0


@pytest.mark.parametrize("special", ["fifo", "link to /dev/zero"])
def test_a_result_that_is_not_a_regular_file_is_named(made, tmp_path, capsys, special):
    plan, folder = made
    copy = tmp_path / "copy"
    shutil.copytree(folder, copy)
    result = _cell(copy, "rstd", 0) / "result.json"
    result.unlink()
    if special == "fifo":
        os.mkfifo(result)
    else:
        result.symlink_to("/dev/zero")
    _refused_everywhere(plan, copy, tmp_path, capsys, "not a regular file")
