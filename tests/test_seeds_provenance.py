"""issue 23, rows 7 and 10: a seeds run's ``result.json`` carries its method, seed,
evaluation seed, episodes and scenario, and every read (``seeds``, ``claims``, ``figures``)
checks them against the plan and the cell: a record copied into another cell, or from a plan
with other evaluation episodes, is one line, exit 2, instead of trusted. A cell whose
``result.json`` was deleted is computed again."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest

from compare.cli import main

PLAN = """
title = "provenance check"
methods = ["rstd", "greedy"]
seeds = [0, 1]
[set]
num_uavs = 2
num_sensors = 4
episode_slots = 4
[budget]
eval_episodes = {episodes}
"""


def _cell(out: Path, method: str, seed: int) -> Path:
    return out / "cells" / f"{method}__episodes=0__seed={seed}"


@pytest.fixture(scope="module")
def made(tmp_path_factory) -> dict[int, tuple[Path, Path]]:
    root = tmp_path_factory.mktemp("provenance")
    out = {}
    for episodes in (2, 3):
        plan = root / f"plan{episodes}.toml"
        plan.write_text(PLAN.format(episodes=episodes), encoding="utf-8")
        folder = root / f"out{episodes}"
        assert main(["seeds", str(plan), "--out", str(folder)]) == 0
        out[episodes] = (plan, folder)
    return out


def _copy(made, tmp_path) -> tuple[Path, Path]:
    plan, folder = made[2]
    copy = tmp_path / "copy"
    shutil.copytree(folder, copy)
    return plan, copy


def _refused_everywhere(plan: Path, folder: Path, tmp_path: Path, capsys, word: str) -> None:
    for argv in (["seeds", str(plan), "--out", str(folder)], ["claims", str(folder)],
                 ["figures", str(folder), "--docs", str(tmp_path / "docs")]):
        capsys.readouterr()
        assert main(argv) == 2, argv
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and "result.json" in err and word in err, (argv, err)
    assert not (tmp_path / "docs").exists()


@pytest.mark.parametrize(("source", "target", "word"), [
    (("greedy", 0), ("rstd", 0), "method"),
    (("rstd", 0), ("rstd", 1), "seed"),
])
def test_a_record_copied_into_another_cell_is_refused(made, tmp_path, capsys, source, target,
                                                       word):
    plan, copy = _copy(made, tmp_path)
    shutil.copy(_cell(copy, *source) / "result.json", _cell(copy, *target) / "result.json")
    _refused_everywhere(plan, copy, tmp_path, capsys, word)


def test_a_record_of_other_evaluation_episodes_is_refused(made, tmp_path, capsys):
    plan, copy = _copy(made, tmp_path)
    other = made[3][1]
    shutil.copy(_cell(other, "greedy", 1) / "result.json", _cell(copy, "greedy", 1)
                / "result.json")
    _refused_everywhere(plan, copy, tmp_path, capsys, "eval_episodes")


def test_every_record_carries_its_run(made):
    record = json.loads((_cell(made[2][1], "greedy", 1) / "result.json").read_text())
    assert {k: record[k] for k in ("method", "seed", "eval_seed", "train_episodes",
                                   "eval_episodes")} == {
        "method": "greedy", "seed": 1, "eval_seed": 0, "train_episodes": 0, "eval_episodes": 2}
    assert record["scenario"] == {"num_uavs": 2, "num_sensors": 4, "episode_slots": 4}


def test_a_cell_whose_result_was_deleted_is_computed_again(made, tmp_path, capsys):
    plan, copy = _copy(made, tmp_path)
    result = _cell(copy, "greedy", 0) / "result.json"
    before = result.read_bytes()
    result.unlink()
    capsys.readouterr()
    assert main(["seeds", str(plan), "--out", str(copy)]) == 0, capsys.readouterr().err
    assert json.loads(result.read_bytes())["avg_aoi"] == json.loads(before)["avg_aoi"]


def test_the_commit_of_the_running_code_is_recorded():
    """In a checkout, versions.json's mfaoi_commit is git's HEAD (+dirty when tracked code
    differs); elsewhere 'unknown'."""
    import subprocess
    from pathlib import Path

    from mfg.runs.files import package_versions, revision_of
    root = Path(__file__).resolve().parents[1]
    head = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=root, capture_output=True,
                          text=True)
    recorded = package_versions()["mfaoi_commit"]
    if head.returncode != 0:
        assert recorded == "unknown"
        return
    assert recorded == revision_of(root)
    assert recorded.removesuffix("+dirty") == head.stdout.strip()


def test_only_code_makes_a_checkout_dirty(tmp_path):
    """A page or note edited in the checkout (as ``seeds --docs docs/reports`` does while its
    runs go on) leaves the recorded commit clean; a changed source file marks it ``+dirty``;
    a folder outside any checkout of this project is ``unknown``."""
    import subprocess

    from mfg.runs.files import revision_of
    if shutil.which("git") is None:
        pytest.skip("no git")
    repo = tmp_path / "repo"
    for name, text in {"mfg/runs/files.py": "x = 1\n", "docs/reports/page.md": "old\n",
                       "README.md": "old\n", "rl/code.py": "y = 1\n"}.items():
        (repo / name).parent.mkdir(parents=True, exist_ok=True)
        (repo / name).write_text(text, encoding="utf-8")
    git = ["git", "-c", "user.email=t@t", "-c", "user.name=t", "-C", str(repo)]
    subprocess.run([*git, "init", "-q"], check=True)
    subprocess.run([*git, "add", "-A"], check=True)
    subprocess.run([*git, "commit", "-qm", "c"], check=True)
    head = subprocess.run([*git, "rev-parse", "--short", "HEAD"], capture_output=True,
                          text=True, check=True).stdout.strip()
    assert revision_of(repo / "rl") == head
    (repo / "docs/reports/page.md").write_text("new\n", encoding="utf-8")
    (repo / "README.md").write_text("new\n", encoding="utf-8")
    assert revision_of(repo / "rl") == head
    (repo / "rl/code.py").write_text("y = 2\n", encoding="utf-8")
    assert revision_of(repo / "rl") == head + "+dirty"
    outside = tmp_path / "elsewhere"
    outside.mkdir()
    assert revision_of(outside) == "unknown"
