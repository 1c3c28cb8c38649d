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
