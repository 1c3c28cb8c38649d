"""Figures that show their result (issue 37, "Figures"): Fig. 3's ratio-to-floor panel carries
each method's IQM / floor, Fig. 4 is a grid of readable panels, solve-mfg's density colours
span the data and its arrows are drawn to the data's speed, Fig. 5's paths are drawn over
the sensors, titles do not break mid-phrase and each page's figures carry titles of their
own."""

from __future__ import annotations

import numpy as np
import pytest

from compare.pages.families import CurveLine, Family, Point
from compare.pages.seed_figures import SWEEPS
from compare.pages.seed_plots import above_floor, sweep_figure, training_figure
from compare.stats import Interval

METHODS = ("rstd", "greedy", "matching", "mfhppo")


def _points() -> list[Point]:
    """Four methods at I = 5, 10, 30: one four times the floor, three within 10% of it."""
    floor = {5: 12.0, 10: 6.5, 30: 2.5}
    excess = {"rstd": 3.0, "greedy": 0.08, "matching": 0.02, "mfhppo": 0.03}
    return [Point(m, x, 5, 400, Interval(floor[x] * (1 + e), floor[x] * (1 + e) - 0.01,
                                         floor[x] * (1 + e) + 0.02), floor[x])
            for m, e in excess.items() for x in floor]


def _family(xs) -> Family:
    return Family("num_uavs", (("num_sensors", 100),), (), tuple((x, f"f{x}") for x in xs))


def _series(ax) -> list[np.ndarray]:
    """The y values of every error-bar series on ``ax``, in drawing order."""
    return [np.asarray(c.lines[0].get_ydata(), dtype=float) for c in ax.containers]


def test_fig3_has_a_ratio_panel_whose_values_are_method_over_floor():
    pts = _points()
    fig = sweep_figure(SWEEPS[0], _family([5, 10, 30]), pts)
    aoi, ratio = fig.axes[:2]
    assert ratio.get_yscale() == "log" and "floor" in ratio.get_ylabel()
    for method, ys, rs in zip(METHODS, _series(aoi), _series(ratio), strict=True):
        mine = [p for p in pts if p.method == method]
        assert ys == pytest.approx([p.iqm.value for p in mine])
        expected = [100 * (p.iqm.value / p.floor - 1) for p in mine]
        assert rs == pytest.approx(expected)  # percent above the floor: IQM / floor - 1
    # the three methods within 10% of the floor are apart on the ratio panel: at I = 30 they
    # span at least a fifth of its height in decades, where on the AoI axis they touch
    low, high = np.log10(ratio.get_ylim())
    near = [np.log10(r[-1]) for r in _series(ratio)[1:]]
    assert (max(near) - min(near)) / (high - low) > 0.2
    lo_aoi, hi_aoi = aoi.get_ylim()
    near_aoi = [y[-1] for y in _series(aoi)[1:]]
    assert (max(near_aoi) - min(near_aoi)) / (hi_aoi - lo_aoi) < 0.01
    assert above_floor([3.0], [2.0]) == pytest.approx([50.0])


def test_fig3_without_floors_draws_the_aoi_panel_only():
    pts = [Point(p.method, p.x, p.runs, p.episodes, p.iqm) for p in _points()]
    fig = sweep_figure(SWEEPS[0], _family([5, 10, 30]), pts)
    assert len(fig.axes) == 1


def _line(method: str, uavs: int) -> CurveLine:
    curve = tuple((float(e), 10.0 / uavs + 1.0 / e) for e in range(1, 30))
    return CurveLine(method, uavs, 30, (curve, curve))


def test_fig4_is_a_grid_of_at_most_three_columns_with_readable_fonts():
    sizes = (1, 5, 10, 20, 30)
    lines = [_line(m, n) for m in ("mfhppo", "madqn") for n in sizes]
    fig = training_figure(_family(sizes), lines)
    panels = [ax for ax in fig.axes if ax.axison]
    assert len(panels) == 5
    width, height = fig.get_size_inches()
    assert width <= 16 and width / height < 2  # was 24 x 5.6 in: five panels in a row
    columns = {round(ax.get_position().x0, 2) for ax in panels}
    assert len(columns) == 3
    assert all(ax.xaxis.label.get_fontsize() >= 11 for ax in panels)
    assert all(t.get_fontsize() >= 10 for ax in panels for t in ax.get_xticklabels())
    legend = next(ax.get_legend() for ax in fig.axes if ax.get_legend() is not None)
    texts = [t.get_text() for t in legend.get_texts()]
    assert texts == ["MF-HPPO (default) (2 seeds)", "MADQN (2 seeds)"]  # one per method
    assert legend.get_texts()[0].get_fontsize() >= 10


def test_solve_mfg_density_colours_span_the_data_not_zero_to_the_top():
    from mfg.plots import density_figure

    L, n = 1000.0, 8
    rng = np.random.default_rng(0)
    m = (0.8 + 0.3 * rng.random((5, n, n))) / L**2  # within 20% of uniform, as solved
    fig = density_figure(m, np.arange(5.0) * 10, np.array([[100.0, 200.0]]), L, "nash")
    ks = [0, 1, 3, 4]  # the four snapshots of five times
    lo, hi = m[ks].min() * L**2, m[ks].max() * L**2
    for ax in fig.axes[:4]:
        assert ax.images[0].get_clim() == pytest.approx((lo, hi))
    assert f"({lo:.2f})" in fig._suptitle.get_text()


def test_solve_mfg_arrows_are_drawn_to_the_fields_own_speeds():
    from mfg.plots import arrow_speed, velocity_figure

    n, h, v_max = 32, 1000.0 / 32, 15.0
    rng = np.random.default_rng(1)
    vx = 0.27 * rng.random((6, n, n))  # at most 0.27 m/s against v_max 15 m/s
    vy = np.zeros_like(vx)
    fig = velocity_figure(vx, vy, h, np.arange(7.0), np.array([[100.0, 200.0]]), 1000.0,
                          "nash")
    unit = arrow_speed(vx, vy, np.array([0, 2, 5]))
    speeds = np.hypot(vx[[0, 2, 5]], vy[[0, 2, 5]])
    assert unit == pytest.approx(np.quantile(speeds[speeds > 0.01 * speeds.max()], 0.95))
    assert unit < 0.27 < v_max
    quiver = next(c for c in fig.axes[0].collections if type(c).__name__ == "Quiver")
    stride = n // 16
    # a quiver of scale s draws u / s data units: the unit speed spans one arrow spacing
    assert unit / quiver.scale == pytest.approx(stride * h)
    assert f"is {unit:.2g} m/s" in fig._suptitle.get_text()


def test_titles_break_between_phrases_not_inside_one():
    from compare.plots import wrapped_title

    tiny = wrapped_title("Tiny sweep: average AoI against the number of UAVs (J = 8, 10 slots)",
                         6.4)
    assert tiny == "Tiny sweep: average AoI against the number of UAVs\n(J = 8, 10 slots)"
    for title in ("Density of the simulated swarm against the mean-field PDE (depot start,"
                  " normal sensors)", "Nash equilibrium against the cooperative optimum:"
                  " price of anarchy", "Consistency: simulated density and average AoI against"
                  " the PDE as the swarm grows"):
        lines = wrapped_title(title, 6.4).split("\n")
        assert len(lines) == 2 and " ".join(lines) == title
        assert all(line.count("(") == line.count(")") for line in lines)  # no break inside
        assert len(lines[-1].split()) > 1  # no word left alone on a line


def _cell(method: str, uavs: int, mean: float, ci: float, tmp_path):
    from compare.pages.figures import CellResult

    return CellResult(method, {"num_uavs": uavs}, 0, tmp_path,
                      {"avg_aoi_mean": mean, "avg_aoi_ci95": ci})


def test_the_tiny_page_clips_a_ci_at_zero_and_keeps_its_title_whole(tmp_path):
    from compare.experiments import Experiment
    from compare.pages.figures import aggregate, aoi_vs_figure

    exp = Experiment("tiny", "Tiny sweep: average AoI against the number of UAVs (J = 8, 10"
                     " slots)", "aoi_vs", ("rstd", "greedy"), (0,),
                     grid=(("num_uavs", (2, 3)),), x="num_uavs")
    rows = [_cell("rstd", 2, 14.6, 3.8, tmp_path), _cell("rstd", 3, 13.6, 6.6, tmp_path),
            _cell("greedy", 2, 8.9, 2.4, tmp_path), _cell("greedy", 3, 5.9, 6.3, tmp_path)]
    agg = aggregate(rows, lambda r: (r.method, r.settings["num_uavs"]))
    fig = aoi_vs_figure(exp, agg, ["rstd", "greedy"], [2, 3])
    ax = fig.axes[0]
    greedy = ax.containers[1]
    (segments,) = [c for c in greedy.lines[2]]  # the vertical error bars
    lows = [seg[:, 1].min() for seg in segments.get_segments()]
    assert lows == pytest.approx([8.9 - 2.4, 0.0])  # 5.9 - 6.3 < 0: clipped at 0
    assert ax.get_title() == "Tiny sweep: average AoI against the number of UAVs\n(J = 8, 10 slots)"


def test_the_two_consistency_figures_have_titles_of_their_own(tmp_path, monkeypatch):
    import compare.plots
    from compare.experiments import Experiment
    from compare.pages.figures import render_consistency

    titles = {}
    real = compare.plots.save_figure

    def keep_title(fig, path):
        titles[path.name] = fig.axes[0].get_title()
        real(fig, path)

    monkeypatch.setattr(compare.plots, "save_figure", keep_title)
    cell = tmp_path / "cell"
    (cell / "records").mkdir(parents=True)
    record = {"sizes": [10, 100], "density_error": [{"rms_error": 0.2}, {"rms_error": 0.07}],
              "aoi_gap": [{"num_uavs": n, "poll_capacity": 30 / n, "episodes": 4,
                           "sim_aoi": 5.8, "sim_ci95": 0.2, "pde_aoi": 5.81, "gap": -0.01}
                          for n in (30, 300)]}
    (cell / "records" / "consistency.json").write_text(__import__("json").dumps(record))
    from compare.pages.figures import CellResult

    exp = Experiment("consistency", "Consistency: the page's own title", "consistency",
                     ("mfg",), (0,))
    render_consistency(exp, [CellResult("mfg", {}, 0, cell, {})], tmp_path)
    assert set(titles) == {"consistency.png", "consistency_aoi.png"}
    density, aoi = titles["consistency.png"], titles["consistency_aoi.png"]
    assert density != aoi and density.startswith("Density") and aoi.startswith("Average AoI")
    assert (tmp_path / "consistency_aoi.png").read_bytes()[:4] == b"\x89PNG"


def test_certify_says_what_its_grey_band_is():
    from compare.certify.cli import gains_figure

    cells = [{"layout": "uniform", "num_uavs": i, "best_hand": "hover", "learned_mean": None,
              "hand": {"hover": {"own_gain": g, "own_gain_ci95": 0.01, "swarm_gain": g,
                                 "swarm_gain_ci95": 0.01, "selection_own_gain": g}}}
             for i, g in ((5, 0.5), (10, -0.2), (30, 0.001))]
    summary = {"uniform": {"sizes": [5, 10, 30], "fits": {"best_own": None, "best_swarm": None}}}
    fig = gains_figure(cells, summary)
    texts = [t.get_text() for t in fig.axes[0].get_legend().get_texts()]
    band = next(t for t in texts if "grey band" in t)
    assert "|gain| < 0.01 s" in band and "linear inside it" in band
    assert not any(t.startswith("linear within") for t in texts)


def test_fig5_paths_are_drawn_thick_over_light_sensors():
    from compare.pages.figures import _draw_paths
    from mfg.plots import subplots

    t = np.linspace(0, 1, 41)[:, None]
    path = np.stack([np.hstack([100 + 30 * t, 200 + 0 * t]),
                     np.hstack([500 + 0 * t, 500 + 10 * t])], axis=1)  # (41, 2 UAVs, 2)
    fig, ax = subplots()
    reach = _draw_paths(ax, {"path": path, "sensors": np.array([[110.0, 200.0]]),
                             "area": np.array(1000.0)})
    assert reach == pytest.approx([30.0, 10.0])  # how far each got from its start
    sensors = ax.collections[0]
    lines = ax.get_lines()
    assert len(lines) == 2 and all(ln.get_linewidth() >= 2 for ln in lines)
    assert all(ln.get_zorder() > sensors.get_zorder() for ln in lines)
    assert np.allclose(sensors.get_facecolor()[0][:3], 0.72)  # light grey, not black
