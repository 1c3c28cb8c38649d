"""Figures of the comparison: distances over time, density heat maps side by side, and the
training curves over seeds (median and bands) that every page over seeds draws (the seeds
page's, Fig. 4's)."""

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
        a.legend(fontsize=8)
    if floor_w1 is not None:  # a policy at its sampling floor is as close as sampling allows
        note_coinciding(ax[1], {policy: w1, "sampling floor": floor_w1}, "m")
    labels = [ln.get_label() for a in ax for ln in a.get_lines()]
    fig.suptitle(f"{policy} in the simulator against the PDE density")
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
            ax.set_title(f"{name}, t = {k * scenario.slot:g} s", fontsize=9)
            label_map_axes(ax)
    axes[0, 0].legend(loc="upper right", fontsize=7)
    # one scale for every panel, so that times and rows compare by eye
    label_colorbar(fig, im, list(axes.ravel()), DENSITY_LABEL)
    fig.suptitle("UAV density: simulator (top) against the PDE (bottom)")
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
