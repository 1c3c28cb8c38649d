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
    ax.plot(t, mean, label=f"{label}, mean of {k} episodes")
    ax.fill_between(t, mean - half, mean + half, alpha=0.3, label="95% CI of the mean")
    _finish(fig, ax, path, "time [s]", "average AoI c(t) [s]",
            "Swarm-average Age of Information over an episode")


SMOOTH_MIN_ITERATIONS = 5  # fewer iterations than this: nothing to smooth, draw them as they are


def centred_moving_average(y: np.ndarray) -> tuple[np.ndarray, int]:
    """(smoothed values, window): an odd window of about a tenth of the points (at least 3),
    centred so that the average does not lag behind the curve; the smoothed values belong
    to points ``w // 2`` to ``len(y) - w // 2 - 1``. Window 1 (no smoothing) for fewer than
    :data:`SMOOTH_MIN_ITERATIONS` points."""
    if len(y) < SMOOTH_MIN_ITERATIONS:
        return y, 1
    w = max(3, len(y) // 10) | 1  # odd: a centre point
    return np.convolve(y, np.ones(w) / w, mode="valid"), w


def plot_learning_curve(path: Path, rows: list[dict[str, Any]], label: str,
                        reference: tuple[str, float] | None = None) -> None:
    """Training average AoI per iteration and its centred moving average against episodes,
    beside ``reference`` (label, value): e.g. the final evaluation's mean."""
    ep = np.array([r["episode"] for r in rows], dtype=float)
    aoi = np.array([r["avg_aoi"] for r in rows], dtype=float)
    smooth, w = centred_moving_average(aoi)
    fig, ax = subplots(figsize=(6.4, 3.8))
    ax.plot(ep, aoi, "o-" if len(aoi) < 30 else "-", ms=3, alpha=0.45,
            label=f"{label}, per iteration")
    if w > 1:
        h = w // 2
        per = int(ep[1] - ep[0]) if len(ep) > 1 else 0
        ax.plot(ep[h:len(ep) - h], smooth,
                label=f"centred moving average ({w} iterations, {w * per} episodes)")
    if reference is not None:
        ax.axhline(reference[1], color="k", ls="--", lw=1, label=reference[0])
    _finish(fig, ax, path, "training episodes", "average AoI of the episode [s]",
            "Learning curve (lower is better)")
