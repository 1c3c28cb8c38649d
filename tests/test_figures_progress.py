"""Figures on scales that show the data, a sampling floor beside the density distances, and
progress that counts what a solve does (issue 11, "Also")."""

import io

import numpy as np
import pytest

from compare.evaluation.density import empirical_density
from compare.plots import plot_density_distances
from mfg.cli import main as solve_main
from mfg.plots import density_range, speed_scale
from mfg.solution_file import load_solution
from mfg.solve_run import Progress
from mfg.system.scenario import Scenario
from rl.mfg_policy import MFGPolicy


@pytest.fixture(scope="module")
def solved(tmp_path_factory):
    out = tmp_path_factory.mktemp("sol") / "mfg"
    assert solve_main(["--set", "num_uavs=4", "--set", "num_sensors=6", "--set",
                       "episode_slots=6", "--set", "solver.n=8", "--out", str(out)]) == 0
    return out


def test_the_velocity_scale_is_the_data_and_the_density_scale_is_shared(solved):
    sol = load_solution(solved)
    ks = np.array([0, 2, 5])
    top = speed_scale(sol.vx, sol.vy, ks)
    assert top == pytest.approx(np.hypot(sol.vx[ks], sol.vy[ks]).max())
    assert 0 < top < 15.0  # the equilibrium is far slower than v_max: a 0-15 scale hid it
    km = np.array([0, 2, 4, 6])
    assert density_range(sol.m, km) == (min(sol.m[k].min() for k in km),
                                        max(sol.m[k].max() for k in km))
    for png in ("density_nash.png", "velocity_nash.png"):
        assert (solved / png).read_bytes()[:4] == b"\x89PNG"


def test_the_density_figure_draws_the_sampling_floor(tmp_path):
    t = np.arange(5.0)
    labels = plot_density_distances(tmp_path / "d.png", t, t / 10, t, "mfg", t / 20, t / 2)
    assert labels.count("sampling floor") == 2
    assert (tmp_path / "d.png").read_bytes()[:4] == b"\x89PNG"


def test_the_solve_progress_counts_iterations_and_shows_the_exploitability(monkeypatch):
    from mfg.runs.progress import INTERVAL_ENV

    monkeypatch.setenv(INTERVAL_ENV, "0")  # a line per iteration
    buf = io.StringIO()
    bar = Progress("nash", 1e-3, file=buf)  # not a terminal: plain lines
    for k, rel in enumerate((1.0, 0.1, 6.4e-4)):
        bar({"iteration": k, "exploitability": 0.5 * rel, "relative_exploitability": rel})
    bar.close()
    last = buf.getvalue().strip().splitlines()[-1]
    assert last.startswith("solve-mfg: nash 3 it, ")
    assert "exploitability 0.00032, 6.40e-04 of the first" in last
    assert "/300" not in last and "%" not in last  # no fraction of max_iter


def test_density_reports_progress_per_episode(solved):
    from mfg.runs.config import load_with_sections
    from mfg.solver_config import SolverConfig
    scenario, _ = load_with_sections(Scenario, {"solver": SolverConfig},
                                     solved / "config.toml")
    done = []
    empirical_density(MFGPolicy(load_solution(solved)), scenario, 8, 5, 0,
                      progress=done.append)
    assert sum(done) == 5


def test_coinciding_curves_are_said_on_the_figure():
    """Two lines with the same values would show as one (issue 24: MF-HPPO under greedy)."""
    from mfg.plots import coinciding, note_coinciding, subplots

    y = np.linspace(10.0, 20.0, 5)
    fig, ax = subplots()
    for v in (y, y.copy(), y + 5):
        ax.plot(v)
    pairs = note_coinciding(ax, {"mfhppo": y, "greedy": y.copy(), "rstd": y + 5}, "m")
    assert [(a, b) for a, b, _ in pairs] == [("mfhppo", "greedy")]
    assert "mfhppo and greedy coincide (identical values)" in ax.texts[0].get_text()
    assert coinciding({"a": y, "b": y + 1e-3}, tol=1e-2)[0][2] == pytest.approx(1e-3)
    # under the axes by default, where it covers no data (Fig. 3a/3b's lines end bottom left);
    # inside their lower-left corner with below=False
    for below in (True, False):
        fig, ax = subplots(constrained_layout=True)
        ax.plot(y)
        ax.plot(y.copy())
        ax.set_xlabel("t")
        note_coinciding(ax, {"mfhppo": y, "greedy": y.copy()}, "s",
                        **({} if below else {"below": False}))
        fig.canvas.draw()
        note = next(t for t in ax.texts if "coincide" in t.get_text()).get_window_extent()
        axes = ax.get_window_extent()
        if below:
            assert note.y1 < ax.xaxis.label.get_window_extent().y0 < axes.y0
        else:
            assert axes.y0 <= note.y0 and note.y1 < axes.y1


def test_learning_curves_are_smoothed_without_lag_and_not_below_five_points():
    from rl.plots import centred_moving_average

    ramp = np.arange(40.0)
    smooth, w = centred_moving_average(ramp)
    assert w % 2 == 1 and w >= 3
    np.testing.assert_allclose(smooth, ramp[w // 2: len(ramp) - w // 2])  # centred: no lag
    assert centred_moving_average(np.arange(4.0))[1] == 1  # too short: drawn as it is


def test_dodged_points_stay_centred_and_nearer_their_own_x():
    from mfg.plots import dodge

    x = np.array([1.0, 10.0, 30.0])
    shifted = [dodge(x, k, 3, log=True) for k in range(3)]
    np.testing.assert_allclose(shifted[1], x)
    assert np.all(shifted[0] < x) and np.all(shifted[2] > x)
    assert np.all(shifted[2][:-1] < x[1:] / 1.5)  # never near the next x
