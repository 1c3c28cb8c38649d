"""Figures of the comparison: distances over time and density heat maps side by side."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from mfg.scenario import Scenario  # noqa: E402


def plot_density_distances(path: Path, t: np.ndarray, l1: np.ndarray, w1: np.ndarray,
                           policy: str) -> None:
    fig, ax = plt.subplots(1, 2, figsize=(9, 3.2))
    ax[0].plot(t, l1)
    ax[0].set_ylabel("L1 = sum |m_sim - m_pde| h^2")
    ax[1].plot(t, w1)
    ax[1].set_ylabel("W1 [m]")
    for a in ax:
        a.set_xlabel("time [s]")
        a.grid(alpha=0.3)
    fig.suptitle(f"{policy} in the simulator against the PDE density")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def plot_heatmaps(path: Path, sim: np.ndarray, pde: np.ndarray, scenario: Scenario,
                  sensors: np.ndarray, policy: str, snapshots: int = 4) -> None:
    """Simulated (top) and PDE (bottom) densities × L² at evenly spaced times, one colour scale
    per column."""
    L = scenario.area
    idx = np.linspace(0, len(sim) - 1, snapshots).round().astype(int)
    fig, axes = plt.subplots(2, snapshots, figsize=(3.2 * snapshots, 6.2), squeeze=False)
    for col, k in enumerate(idx):
        vmax = max(sim[k].max(), pde[k].max()) * L * L
        for row, (m, name) in enumerate(((sim[k], f"{policy} (simulator)"), (pde[k], "PDE"))):
            ax = axes[row, col]
            im = ax.imshow(m.T * L * L, origin="lower", extent=(0, L, 0, L), vmin=0, vmax=vmax,
                           cmap="viridis")
            ax.scatter(sensors[:, 0], sensors[:, 1], s=6, c="white", edgecolors="k",
                       linewidths=0.3)
            ax.set_title(f"{name}, t = {k * scenario.slot:g} s", fontsize=9)
            fig.colorbar(im, ax=ax, fraction=0.046)
    fig.suptitle("UAV density x L^2: simulator (top) vs PDE (bottom)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
