"""The figures of the pages over training seeds (:mod:`compare.pages.seed_figures`): Fig. 3a/3b as
two panels, the average AoI and how far above the relaxation floor each method is, and Fig. 4
as a grid of training-curve panels, one per swarm size.

The best methods of Fig. 3 lie within a few percent of the relaxation floor while the worst
are up to four times above it: on the AoI axis alone they draw as one line. The second panel
gives each point's IQM / floor − 1 in percent on a log axis, where 1% and 10% above the floor
are as far apart as 10% and 100%."""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np
from matplotlib.figure import Figure
from matplotlib.ticker import FixedLocator, FuncFormatter, NullLocator

from compare.pages.families import CurveLine, Family, Point, Sweep
from compare.plots import plot_seed_curves
from mfg.plots import MARKERS, dodge, note_coinciding, subplots
from rl.methods import variant

FONT = 12  # points: axis labels of the seeds figures (tick labels and legends one less)
TITLE_FONT = 13  # points: the figure's title
RATIO_TICKS = (0.1, 0.2, 0.5, 1, 2, 5, 10, 20, 50, 100, 200, 500, 1000)  # percent above floor
COLUMNS = 3  # panels per row of Fig. 4


def _methods(items: Sequence[Any]) -> list[str]:
    return list(dict.fromkeys(i.method for i in items))


def above_floor(values: Sequence[float], floor: Sequence[float]) -> np.ndarray:
    """How far ``values`` lie above ``floor`` in percent: 100 (value / floor − 1)."""
    return 100.0 * (np.asarray(values, dtype=float) / np.asarray(floor, dtype=float) - 1.0)


def _percent_axis(ax: Any, values: np.ndarray) -> None:
    """A log y axis ticked at 1, 2, 5 × 10^k percent over the values' range."""
    ax.set_yscale("log")
    lo, hi = float(values.min()), float(values.max())
    ax.set_ylim(lo / 1.5, hi * 1.5)
    ticks = [t for t in RATIO_TICKS if lo / 1.5 <= t <= hi * 1.5]
    ax.yaxis.set_major_locator(FixedLocator(ticks))
    ax.yaxis.set_major_formatter(FuncFormatter(lambda v, _: f"{v:g}%"))
    ax.yaxis.set_minor_locator(NullLocator())


def sweep_figure(sweep: Sweep, fam: Family, pts: Sequence[Point]) -> Figure:
    """Fig. 3a or 3b: the IQM per method against the setting with its 95% CI (left), and the
    same IQM and CI as percent above the relaxation floor of the same episodes on a log axis
    (right: the methods within a few percent of the floor, one line on the left, apart)."""
    floored = [p for p in pts if p.floor > 0]
    fig, axes = subplots(1, 2 if floored else 1, squeeze=False, figsize=(13, 5.6),
                         constrained_layout=True)
    aoi, ratio = axes[0][0], (axes[0][1] if floored else None)
    methods = _methods(pts)
    ratios: dict[str, np.ndarray] = {}
    for k, m in enumerate(methods):
        mine = [p for p in pts if p.method == m]
        style = dict(marker=MARKERS[k % len(MARKERS)], markersize=6, capsize=3,
                     color=f"C{k % 10}", label=variant(m).label)
        x = dodge(np.array([p.x for p in mine], dtype=float), k, len(methods), sweep.log_x)
        y = np.array([p.iqm.value for p in mine])
        # side by side at each x, each its own marker: no point hides under another's
        aoi.errorbar(x, y, yerr=[y - [p.iqm.low for p in mine], [p.iqm.high for p in mine] - y],
                     **style)
        if ratio is not None and all(p.floor > 0 for p in mine):
            fl = [p.floor for p in mine]
            r = above_floor(y, fl)
            # the floor is that of the point's own episodes: the CI scales with it
            lo, hi = above_floor([p.iqm.low for p in mine], fl), above_floor(
                [p.iqm.high for p in mine], fl)
            ratio.errorbar(x, r, yerr=[np.maximum(r - lo, 0), np.maximum(hi - r, 0)], **style)
            ratios[variant(m).label] = r
    floors = sorted({(float(p.x), p.floor) for p in floored})
    if floors:  # no policy scores below it: where each method stands
        fx, fy = zip(*floors, strict=True)
        aoi.plot(fx, fy, "k--", lw=1, label="relaxation floor (no policy below it)")
    symbol = {"num_uavs": "I", "num_sensors": "J"}[sweep.key]
    for ax in (a for a in (aoi, ratio) if a is not None):
        if sweep.log_x:
            ax.set_xscale("log")
            ax.minorticks_off()
        ax.set_xticks(fam.xs, [str(x) for x in fam.xs])
        ax.set_xlabel(f"{sweep.axis} {symbol}", fontsize=FONT)
        ax.tick_params(labelsize=FONT - 1)
        ax.grid(alpha=0.3)
    aoi.set_ylabel("average AoI [s] (IQM over training seeds)", fontsize=FONT)
    aoi.set_title("average AoI", fontsize=FONT)
    if ratio is not None:
        _percent_axis(ratio, np.concatenate([v for v in ratios.values()]))
        ratio.set_ylabel("above the relaxation floor [%] (log axis)", fontsize=FONT)
        ratio.set_title("IQM / floor − 1: how far above the floor", fontsize=FONT)
        if len({len(v) for v in ratios.values()}) == 1:
            note_coinciding(ratio, ratios, "%")
    fig.legend(*aoi.get_legend_handles_labels(), loc="outside lower center",
               ncol=min(5, len(methods) + 1), fontsize=FONT - 1)
    fig.suptitle(f"{sweep.figure} over seeds ({fam.where}): IQM and its 95% bootstrap CI",
                 fontsize=TITLE_FONT)
    return fig


def _seeds_text(counts: set[int]) -> str:
    lo, hi = min(counts), max(counts)
    return f"{hi} seed{'s' if hi > 1 else ''}" if lo == hi else f"{lo}–{hi} seeds"


def training_figure(fam: Family, lines: Sequence[CurveLine]) -> Figure:
    """Fig. 4: one panel per swarm size (their AoI levels differ several-fold, so one axis
    would flatten the large swarms), :data:`COLUMNS` to a row, one colour per method in every
    panel, bands as the seeds page's (:func:`compare.plots.plot_seed_curves`), and one legend
    of the methods for every panel (in the grid's free cell, or under it)."""
    sizes = sorted({c.num_uavs for c in lines})
    cols = min(COLUMNS, len(sizes))
    rows = math.ceil(len(sizes) / cols)
    fig, axes = subplots(rows, cols, squeeze=False, figsize=(5.2 * cols, 4.2 * rows + 0.8),
                         constrained_layout=True)
    methods = _methods(lines)
    colours = {m: f"C{k}" for k, m in enumerate(methods)}
    handles: dict[str, Any] = {}
    for ax, n in zip(axes.ravel(), sizes, strict=False):
        for c in lines:
            if c.num_uavs == n:
                handles.setdefault(c.method, plot_seed_curves(ax, c.curves, c.label,
                                                              color=colours[c.method]))
        ax.set_title(f"I = {n}", fontsize=FONT)
        ax.set_xlabel("training episode", fontsize=FONT)
        ax.tick_params(labelsize=FONT - 1)
        ax.grid(alpha=0.3)
    for row in axes:
        row[0].set_ylabel("training average AoI [s]", fontsize=FONT)
    labels = [f"{variant(m).label} ({_seeds_text({len(c.curves) for c in lines if c.method == m})})"
              for m in methods]
    free = list(axes.ravel()[len(sizes):])
    for ax in free:
        ax.set_axis_off()
    if free:
        free[0].legend([handles[m] for m in methods], labels, loc="center", fontsize=FONT - 1,
                       title="median over seeds; bands: IQR, min–max", title_fontsize=FONT - 1)
    else:
        fig.legend([handles[m] for m in methods], labels, loc="outside lower center",
                   ncol=min(3, len(methods)), fontsize=FONT - 1)
    fig.suptitle(f"Fig. 4 over seeds ({fam.where}): median over seeds, IQR and min-max bands",
                 fontsize=TITLE_FONT)
    return fig
