"""The report command regenerates a small report end to end (tiny budget) with valid PNGs."""

from pathlib import Path

import matplotlib.image as mpimg
import pytest

from compare.cli import main

MINI = """
title = "Mini: AoI against UAVs"
figure = "aoi_vs"
x = "num_uavs"
methods = ["rstd", "greedy", "mfg"]
seeds = [0, 1]
[set]
num_sensors = 8
episode_slots = 6
[grid]
num_uavs = [3]
"""


def test_tiny_report_end_to_end(tmp_path):
    exp = tmp_path / "mini.toml"
    exp.write_text(MINI)
    out, runs = tmp_path / "reports", tmp_path / "runs"
    args = ["report", str(exp), "--budget", "tiny", "--runs", str(runs), "--out", str(out)]
    assert main(args) == 0
    page = (out / "mini.md").read_text()
    assert "mfaoi-compare report" in page and "--budget tiny" in page
    assert "3 of 3 cells finished" in page and "| 3 |" in page
    img = mpimg.imread(out / "mini.png")
    assert img.ndim == 3 and img.shape[0] > 100
    csv_rows = (out / "mini.csv").read_text().splitlines()
    assert csv_rows[0] == "method,num_uavs,avg_aoi_mean,ci95,seeds" and len(csv_rows) == 4
    index = (out / "README.md").read_text()
    assert "[Mini: AoI against UAVs](mini.md)" in index
    # no learner ran: the paper's claims are listed, none tested (compare/pages/claims.py's table)
    assert "## The paper's claims in these runs" in index
    assert "| 45% | not run |" in index and "(`mfhppo` vs" not in index
    # A second run resumes: every cell is kept, the pages come out the same; a page another
    # command wrote into the folder keeps its link in the regenerated index.
    before = (out / "mini.csv").read_text()
    (out / "certify.md").write_text("# Certificates of another command\n\nbody\n")
    assert main(args) == 0
    assert (out / "mini.csv").read_text() == before
    index = (out / "README.md").read_text()
    assert "[Certificates of another command](certify.md)" in index
    assert "[Mini: AoI against UAVs](mini.md)" in index


@pytest.mark.parametrize("marker, fragment", [
    ("plan.toml", "is a folder of mfaoi-compare seeds, not an experiment file: draw it with"
                  " mfaoi-compare figures run or mfaoi-compare claims run"),
    ("sweep.json", "is a sweep folder, not an experiment file: draw it with mfaoi-compare"
                   " figures run or mfaoi-compare claims run"),
])
def test_a_run_folder_given_to_report_names_the_commands_that_draw_it(tmp_path, capsys,
                                                                      monkeypatch, marker,
                                                                      fragment):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "run").mkdir()
    (tmp_path / "run" / marker).write_text("")
    assert main(["report", "run", "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert fragment in err and err.count("\n") == 1
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize("args, fragment", [
    (["report", "missing.toml"], "does not exist"),
    (["report", "--workers", "0", "experiments/tiny.toml"], "--workers = 0"),
])
def test_report_bad_input(tmp_path, capsys, args, fragment, monkeypatch):
    monkeypatch.chdir(tmp_path)
    if "experiments/tiny.toml" in args:
        (tmp_path / "experiments").mkdir()
        (tmp_path / "experiments" / "tiny.toml").write_text(MINI)
    assert main(args + ["--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert fragment in err and err.count("\n") == 1
    assert not (tmp_path / "o").exists()


LEARNED = """
title = "Mini: learners"
figure = "{figure}"
methods = ["mfhppo", "greedy"]
seeds = [0]
[set]
num_sensors = 6
num_uavs = 2
area = 200.0  # every sensor in reach: hovering pays, the learner trains unguided
"""


@pytest.mark.parametrize("figure", ["learning_curves", "trajectories"])
def test_learner_figures_render(tmp_path, figure):
    """A learner trained for one PPO iteration: its learning curve and its trajectories."""
    exp = tmp_path / "learned.toml"
    exp.write_text(LEARNED.format(figure=figure))
    out = tmp_path / "reports"
    assert main(["report", str(exp), "--budget", "tiny", "--runs", str(tmp_path / "runs"),
                 "--out", str(out)]) == 0
    page = (out / "learned.md").read_text()
    assert "2 of 2 cells finished" in page
    assert mpimg.imread(out / "learned.png").shape[0] > 100
    if figure == "learning_curves":
        rows = (out / "learned.csv").read_text().splitlines()
        assert rows[1].startswith("mfhppo,")  # greedy does not train: no curve


def test_unusable_places_and_invalid_grids_exit_2_and_write_nothing(tmp_path, capsys):
    bad_grid = tmp_path / "bad.toml"
    bad_grid.write_text(MINI.replace("num_uavs = [3]", "num_uavs = [0, 3]"))
    assert main(["report", str(bad_grid), "--runs", str(tmp_path / "runs"),
                 "--out", str(tmp_path / "o")]) == 2
    assert "num_uavs = 0 is out of range: allowed [1, 100000]" in capsys.readouterr().err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bad.toml"]
    from compare.engine.cli import main as sweep_main
    from rl.cli import main as train_main

    other = tmp_path / "not_a_sweep"
    other.mkdir()
    (other / "keep.txt").write_text("x")
    tiny = Path(__file__).resolve().parents[1] / "experiments" / "tiny.toml"
    assert sweep_main([str(tiny), "--out", str(other)]) == 2
    assert "is not a sweep folder" in capsys.readouterr().err
    assert [p.name for p in other.iterdir()] == ["keep.txt"]
    assert train_main(["--algo", "rstd", "--out", "/proc/nowhere/run"]) == 2
    err = capsys.readouterr().err
    assert "cannot use" in err and err.count("\n") == 1


CONSISTENCY = """
title = "Mini: consistency"
figure = "consistency"
methods = ["mfg"]
seeds = [0]
[set]
num_uavs = 3
num_sensors = 4
episode_slots = 4
"solver.n" = 8
"solver.jit" = false
# The cell solves --mode both: on n <= nlp_max_n (default 8) that adds the full cooperative
# IPOPT NLP check, which took 95% of this test's time and is not what the page shows.
"solver.nlp_max_n" = 4
"""


def test_consistency_report_has_the_density_and_the_aoi_checks(tmp_path, monkeypatch):
    """The consistency page: density error per swarm size, and the AoI of the simulator
    against the PDE's for I = 3, 30, 300 at capacity 3 / I (figure, table, CSV)."""
    exp = tmp_path / "mini_consistency.toml"
    exp.write_text(CONSISTENCY)
    out = tmp_path / "reports"
    assert main(["report", str(exp), "--budget", "tiny", "--runs", str(tmp_path / "runs"),
                 "--out", str(out)]) == 0
    page = (out / "mini_consistency.md").read_text()
    assert "![mini_consistency](mini_consistency.png)" in page
    assert "![mini_consistency_aoi](mini_consistency_aoi.png)" in page
    assert mpimg.imread(out / "mini_consistency_aoi.png").shape[0] > 100
    rows = (out / "mini_consistency_aoi.csv").read_text().splitlines()
    assert rows[0] == ("seed,num_uavs,poll_capacity,episodes,sim_avg_aoi,sim_ci95,pde_avg_aoi,"
                       "gap")
    cells = [r.split(",") for r in rows[1:]]
    assert [c[1] for c in cells] == ["3", "30", "300"] and [c[2] for c in cells] == ["1", "0.1",
                                                                                      "0.01"]
    assert all(c[3] == "4" for c in cells)  # the tiny budget's eval_episodes
    for c in cells:  # gap = simulator - PDE, as written
        assert abs(float(c[7]) - (float(c[4]) - float(c[6]))) < 2e-4
    # The page only reads the mfg cell's records/consistency.json: re-drawn with the checks
    # disabled, it comes out the same.
    import compare.evaluation.consistency

    tables = [(out / f"mini_consistency{s}.csv").read_text() for s in ("", "_aoi")]
    for name in ("density_error_vs_swarm_size", "aoi_gap_vs_swarm_size"):
        monkeypatch.setattr(compare.evaluation.consistency, name, None)  # calling it would raise
    assert main(["report", str(exp), "--budget", "tiny", "--runs", str(tmp_path / "runs"),
                 "--out", str(out), "--no-run"]) == 0
    assert [(out / f"mini_consistency{s}.csv").read_text() for s in ("", "_aoi")] == tables
