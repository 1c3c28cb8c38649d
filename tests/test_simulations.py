"""The simulations a page draws run as the cells' last command (compare.simulations) and the
renderers only read their records: a page re-drawn with every simulator disabled comes out the
same."""

import numpy as np
import pytest

from compare.cli import main
from compare.evaluation.page_records import FLOOR, POSITIONS, RECORDS_DIR, read_record
from compare.experiments import load_experiment
from compare.simulations import main as record_main

DENSITY = """
title = "Mini: density"
figure = "density"
methods = ["mfg", "greedy"]
seeds = [0]
[set]
num_uavs = 3
num_sensors = 4
episode_slots = 4
"""


def no_simulation(monkeypatch) -> None:
    """Every way a renderer could fly a swarm raises."""
    def refuse(*args, **kwargs):
        raise AssertionError("a renderer simulated")

    import compare.evaluation.consistency
    import compare.evaluation.density
    import rl.evaluate

    for module, name in ((rl.evaluate, "run_episodes"), (rl.evaluate, "evaluate"),
                         (compare.evaluation.density, "episode_positions"),
                         (compare.evaluation.consistency, "density_error_vs_swarm_size"),
                         (compare.evaluation.consistency, "aoi_gap_vs_swarm_size")):
        monkeypatch.setattr(module, name, refuse)


def report(exp, tmp_path, *extra) -> int:
    return main(["report", str(exp), "--budget", "tiny", "--runs", str(tmp_path / "runs"),
                 "--out", str(tmp_path / "reports"), *extra])


@pytest.mark.slow  # two cells end to end (65 s at load 5); the consistency page's re-draw
# without simulating is checked in CI by tests/test_report.py
def test_density_cells_record_positions_and_the_page_only_reads_them(tmp_path, monkeypatch):
    exp = tmp_path / "mini_density.toml"
    exp.write_text(DENSITY)
    assert report(exp, tmp_path) == 0
    cells = {p.name.split("__")[0]: p for p in (tmp_path / "runs" / "mini_density" /
                                                "cells").iterdir()}
    positions = read_record(cells["greedy"], POSITIONS)["positions"]
    assert positions.shape == (5, 50, 3, 2)  # slots 0..4, 50 episodes, 3 UAVs, (x, y)
    assert read_record(cells["mfg"], FLOOR)["w1"].shape == (5,)
    assert not (cells["greedy"] / RECORDS_DIR / FLOOR).exists()  # the floor is the PDE's
    table = (tmp_path / "reports" / "mini_density.csv").read_text()
    assert [r.split(",")[0] for r in table.splitlines()[1:]] == ["mfg", "greedy"]
    no_simulation(monkeypatch)
    assert report(exp, tmp_path, "--no-run") == 0
    assert (tmp_path / "reports" / "mini_density.csv").read_text() == table


def test_only_the_figures_that_draw_a_simulation_add_its_command(tmp_path):
    exp = tmp_path / "mini_density.toml"
    exp.write_text(DENSITY)
    cells = load_experiment(exp).cells()
    assert {c.record for c in cells} == {"positions"}
    (tmp_path / "aoi.toml").write_text(DENSITY.replace('"density"', '"aoi_vs"\nx = "num_uavs"')
                                       + "[grid]\nnum_uavs = [3]\n")
    assert {c.record for c in load_experiment(tmp_path / "aoi.toml").cells()} == {None}
    consistency = DENSITY.replace('"density"', '"consistency"')
    (tmp_path / "c.toml").write_text(consistency)
    assert {c.method: c.record for c in load_experiment(tmp_path / "c.toml").cells()} == {
        "mfg": "consistency", "greedy": None}  # the check flies the solved PDE only


@pytest.mark.parametrize("args, fragment", [
    (["positions", "--method", "greedy", "--episodes", "1"], "--episodes = 1 is out of range"),
    (["consistency", "--method", "greedy"], "--method must be mfg"),
    (["positions", "--method", "nope"], "--method 'nope' is not allowed"),
    (["positions", "--method", "greedy"], "holds no run/ folder"),
])
def test_bad_input_is_one_line_exit_2(tmp_path, capsys, args, fragment):
    (tmp_path / "cell").mkdir()
    if fragment != "holds no run/ folder":
        (tmp_path / "cell" / "run").mkdir()
    assert record_main([args[0], "--cell", str(tmp_path / "cell"), *args[1:]]) == 2
    err = capsys.readouterr().err
    assert fragment in err and err.count("\n") == 1
    assert not (tmp_path / "cell" / RECORDS_DIR).exists()


def test_a_missing_record_is_none(tmp_path):
    assert read_record(tmp_path, POSITIONS) is None
    np.savez_compressed((tmp_path / RECORDS_DIR).mkdir() or tmp_path / RECORDS_DIR / "x.npz",
                        a=np.arange(3))
    assert read_record(tmp_path, "x.npz")["a"].tolist() == [0, 1, 2]
