"""Figures of simulator runs and training (drawn and saved as :mod:`mfg.plots` says)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from mfg.plots import save_figure, subplots


def _finish(fig, ax, path: Path, xlabel: str, ylabel: str, title: str) -> None:
    """Labels, title, grid and legend; save (:func:`mfg.plots.save_figure`)."""
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    ax.grid(alpha=0.3)
    ax.legend()
    fig.tight_layout()
    save_figure(fig, path)


def plot_aoi_over_time(path: Path, costs: np.ndarray, slot: float, label: str) -> None:
    """Mean swarm-average AoI per slot over K episodes, with a 95% band across episodes."""
    t = np.arange(1, costs.shape[0] + 1) * slot
    mean = costs.mean(axis=1)
    k = costs.shape[1]
    half = 1.96 * costs.std(axis=1, ddof=1) / np.sqrt(k) if k > 1 else np.zeros_like(mean)
    fig, ax = subplots(figsize=(6, 3.5))
    ax.plot(t, mean, label=f"{label} (K = {k})")
    ax.fill_between(t, mean - half, mean + half, alpha=0.3, label="95% CI of the mean")
    _finish(fig, ax, path, "time [s]", "average AoI c(t) [s]",
            "Swarm-average Age of Information over an episode")


def plot_learning_curve(path: Path, rows: list[dict[str, Any]], label: str) -> None:
    """Training average AoI per iteration and its moving average, against episodes."""
    ep = np.array([r["episode"] for r in rows], dtype=float)
    aoi = np.array([r["avg_aoi"] for r in rows], dtype=float)
    w = max(1, len(aoi) // 20)
    smooth = np.convolve(aoi, np.ones(w) / w, mode="valid")
    fig, ax = subplots(figsize=(6, 3.5))
    ax.plot(ep, aoi, alpha=0.35, label=f"{label}, per iteration")
    ax.plot(ep[w - 1:], smooth, label=f"moving average ({w} iterations)")
    _finish(fig, ax, path, "training episodes", "average AoI [s]", "Learning curve")
