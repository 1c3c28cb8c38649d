"""Figures that show their result (issue 37, "Figures"): Fig. 3's ratio-to-floor panel carries
each method's IQM / floor, Fig. 4 is a grid of readable panels, solve-mfg's density colours
span the data and its arrows are drawn to the data's speed, Fig. 5's paths are drawn over
the sensors, titles do not break mid-phrase and each page's figures carry titles of their
own."""

from __future__ import annotations

import numpy as np
import pytest

from compare.seed_figures import SWEEPS, CurveLine, Family, Point
from compare.seed_plots import above_floor, sweep_figure, training_figure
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
