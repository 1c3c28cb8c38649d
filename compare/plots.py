"""Figures of the comparison: the convention every page's figure follows (:data:`FIGSIZE`,
:data:`TITLE_SIZE` and :data:`LEGEND_SIZE` points, a title wrapped to the figure's width, a grid,
the legend, then :func:`mfg.plots.save_figure`: :func:`finish`), distances over time, density
heat maps side by side, and the training curves over seeds (median and bands) that every page
over seeds draws (Fig. 4 of the seeds page and of the report's learning-curve pages)."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from mfg.plots import (
    DENSITY_LABEL,
    label_colorbar,
    label_map_axes,
    note_coinciding,
    save_figure,
    subplots,
)
from mfg.system.scenario import Scenario

FIGSIZE = (6.4, 4.0)  # inches of a single-panel page figure
TITLE_SIZE = 10  # points: a figure's title
PANEL_TITLE_SIZE = 9  # points: one panel's title in a figure of several
LEGEND_SIZE = 8  # points
CHARS_PER_INCH = 11  # characters of a TITLE_SIZE title per inch of figure width


def _break_kinds(text: str) -> dict[int, int]:
    """Each space of ``text`` where a line may break, with its cost: 0 between phrases
    (after a colon, semicolon or comma, before a parenthesis or a dash), 1 elsewhere
    outside parentheses, 3 inside them."""
    kinds, depth = {}, 0
    for i, ch in enumerate(text):
        depth += (ch == "(") - (ch == ")")
        if ch != " ":
            continue
        phrase = text[i - 1:i] in (":", ";", ",") or text[i + 1:i + 2] in ("(", "—")
        kinds[i] = 3 if depth > 0 else (0 if phrase else 1)
    return kinds


def wrapped_title(title: str, width_in: float) -> str:
    """``title`` wrapped to a figure ``width_in`` inches wide (nothing cropped): as few lines
    as fit, broken between phrases where they can be (after a colon or comma, before a
    parenthesis), never inside a parenthesis where another break fits as well."""
    from functools import cache

    width = max(20, int(CHARS_PER_INCH * width_in) - 8)
    text = " ".join(title.split())
    kinds = _break_kinds(text)

    @cache
    def best(start: int) -> tuple[int, int, tuple[int, ...]]:
        """(lines, cost, break positions) of the best wrapping of text[start:]."""
        if len(text) - start <= width:
            return 1, 0, ()
        options = [(lines + 1, cost + kinds[i], -i, (i, *cuts))
                   for i in kinds if start < i <= start + width
                   for lines, cost, cuts in [best(i + 1)]]
        if not options:  # a word longer than the line: cut it
            lines, cost, cuts = best(start + width)
            return lines + 1, cost + 5, (start + width, *cuts)
        lines, cost, _, cuts = min(options)
        return lines, cost, cuts

    edges = [0, *best(0)[2], len(text)]
    return "\n".join(text[a:b].strip() for a, b in zip(edges, edges[1:], strict=False))


def dress(fig, ax, title: str, xlabel: str, ylabel: str) -> None:
    """A single-panel page figure by the convention: axis labels, the title wrapped to the
    figure's width, a grid, the legend when a line has a label."""
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.set_title(wrapped_title(title, fig.get_figwidth()), fontsize=TITLE_SIZE)
    ax.grid(alpha=0.3, which="both")
    if ax.get_legend_handles_labels()[0]:
        ax.legend(fontsize=LEGEND_SIZE)
    fig.tight_layout()


def finish(fig, ax, title: str, path: Path, xlabel: str, ylabel: str) -> None:
    """:func:`dress` the figure, then save it to ``path``."""
    dress(fig, ax, title, xlabel, ylabel)
    save_figure(fig, path)


def plot_density_distances(path: Path, t: np.ndarray, l1: np.ndarray, w1: np.ndarray,
                           policy: str, floor_l1: np.ndarray | None = None,
                           floor_w1: np.ndarray | None = None) -> list[str]:
    """L1 and W1 over time, each beside its sampling floor (the distance that as many samples
    of the PDE density itself leave) when given; returns the labels of the lines drawn."""
    fig, ax = subplots(1, 2, figsize=(9, 3.2))
    ax[0].plot(t, l1, label=policy)
    ax[0].set_ylabel("L1 = sum |m_sim - m_pde| h^2")
    ax[1].plot(t, w1, label=policy)
    ax[1].set_ylabel("W1 to the PDE density [m]")
    for a, floor in ((ax[0], floor_l1), (ax[1], floor_w1)):
        if floor is not None:
            a.plot(t, floor, "k--", label="sampling floor")
        a.set_xlabel("time [s]")
        a.grid(alpha=0.3)
        a.legend(fontsize=LEGEND_SIZE)
    if floor_w1 is not None:  # a policy at its sampling floor is as close as sampling allows
        note_coinciding(ax[1], {policy: w1, "sampling floor": floor_w1}, "m")
    labels = [ln.get_label() for a in ax for ln in a.get_lines()]
    fig.suptitle(f"{policy} in the simulator against the PDE density", fontsize=TITLE_SIZE)
    fig.tight_layout()
    save_figure(fig, path)
    return labels


def plot_heatmaps(path: Path, sim: np.ndarray, pde: np.ndarray, scenario: Scenario,
                  sensors: np.ndarray, policy: str, snapshots: int = 4) -> None:
    """Simulated (top) and PDE (bottom) densities × L² at evenly spaced times, on one colour
    scale for every panel (so times and rows compare by eye)."""
    L = scenario.area
    idx = np.linspace(0, len(sim) - 1, snapshots).round().astype(int)
    fig, axes = subplots(2, snapshots, figsize=(3.3 * snapshots, 6.8), squeeze=False,
                         constrained_layout=True)
    vmax = max(sim[idx].max(), pde[idx].max()) * L * L
    for col, k in enumerate(idx):
        for row, (m, name) in enumerate(((sim[k], f"{policy} (simulator)"), (pde[k], "PDE"))):
            ax = axes[row, col]
            im = ax.imshow(m.T * L * L, origin="lower", extent=(0, L, 0, L), vmin=0, vmax=vmax,
                           cmap="viridis")
            ax.scatter(sensors[:, 0], sensors[:, 1], s=6, c="white", edgecolors="k",
                       linewidths=0.3, label="sensors")
            ax.set_title(f"{name}, t = {k * scenario.slot:g} s", fontsize=PANEL_TITLE_SIZE)
            label_map_axes(ax)
    axes[0, 0].legend(loc="upper right", fontsize=LEGEND_SIZE)
    # one scale for every panel, so that times and rows compare by eye
    label_colorbar(fig, im, list(axes.ravel()), DENSITY_LABEL)
    fig.suptitle("UAV density: simulator (top) against the PDE (bottom)", fontsize=TITLE_SIZE)
    save_figure(fig, path)


def plot_seed_curves(ax, runs: Sequence[Sequence[Sequence[float]]], label: str,
                     **style: Any) -> Any:
    """One learner's training curves over seeds on ``ax``: the median training AoI per episode
    (over the episodes every seed reached), the band between the lowest and highest seed and
    the interquartile band; ``style`` (colour, dashes) goes to the median's line, returned."""
    n = min(len(c) for c in runs)
    ep = np.array([c[0] for c in runs[0][:n]])
    y = np.array([[c[1] for c in run[:n]] for run in runs])
    seeds = f"{len(runs)} seed{'s' if len(runs) > 1 else ''}"
    marker = style.pop("marker", "o")  # a curve of one or two points shows as its markers
    line, = ax.plot(ep, np.median(y, axis=0), marker=marker if n < 3 else None,
                    label=f"{label} ({seeds})", **style)
    ax.fill_between(ep, y.min(axis=0), y.max(axis=0), color=line.get_color(), alpha=0.12)
    ax.fill_between(ep, *np.percentile(y, [25, 75], axis=0), color=line.get_color(),
                    alpha=0.25)
    return line
