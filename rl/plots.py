"""Figures of simulator runs (matplotlib, Agg backend: no display needed)."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402


def plot_aoi_over_time(path: Path, costs: np.ndarray, slot: float, label: str) -> None:
    """Mean swarm-average AoI per slot over K episodes, with a 95% band across episodes."""
    t = np.arange(1, costs.shape[0] + 1) * slot
    mean = costs.mean(axis=1)
    k = costs.shape[1]
    half = 1.96 * costs.std(axis=1, ddof=1) / np.sqrt(k) if k > 1 else np.zeros_like(mean)
    fig, ax = plt.subplots(figsize=(6, 3.5))
    ax.plot(t, mean, label=f"{label} (K = {k})")
    ax.fill_between(t, mean - half, mean + half, alpha=0.3, label="95% CI of the mean")
    ax.set_xlabel("time [s]")
    ax.set_ylabel("average AoI c(t) [s]")
    ax.set_title("Swarm-average Age of Information over an episode")
    ax.grid(alpha=0.3)
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
