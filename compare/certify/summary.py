"""The summaries of :mod:`compare.certify.certificates`'s cells: the best deviation of a cell, its
pooled learned gains, the log-log slope against I, and their text for the report page."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from compare.stats import loglog_fit, mean_ci95
from rl.deviation_game import MOTION_ONLY


def _pool(runs: list[dict]) -> dict[str, float] | None:
    """The mean over training seeds of the learned gains; its CI combines the seeds' paired
    CIs (independent seeds) when there is one seed per run, else the spread over seeds."""
    if not runs:
        return None
    out = {}
    for key in ("own_gain", "swarm_gain"):
        vals = np.array([r[key] for r in runs])
        if len(runs) == 1:
            out[key], out[key + "_ci95"] = float(vals[0]), runs[0][key + "_ci95"]
        else:
            out[key], out[key + "_ci95"] = mean_ci95(vals)
    return out


def best_motion_only(cell: dict[str, Any]) -> tuple[str, float, float] | None:
    """(name, own gain, CI) of the best motion-only hand-designed deviation (by its own gain
    on the selection episodes), or None when the cell has none."""
    names = [n for n in cell["hand"] if n in MOTION_ONLY]
    if not names:
        return None
    best = max(names, key=lambda n: cell["hand"][n]["selection_own_gain"])
    return best, cell["hand"][best]["own_gain"], cell["hand"][best]["own_gain_ci95"]


def best_deviation(cell: dict[str, Any]) -> tuple[str, float, float]:
    """(name, own gain, its CI) of the cell's best deviation found: the learned best response
    (pooled over seeds) or the best hand-designed one, whichever gains more."""
    options = []
    if cell["best_hand"] is not None:
        h = cell["hand"][cell["best_hand"]]
        options.append((cell["best_hand"], h["own_gain"], h["own_gain_ci95"]))
    if cell["learned_mean"] is not None:
        m = cell["learned_mean"]
        options.append(("learned", m["own_gain"], m["own_gain_ci95"]))
    return max(options, key=lambda o: o[1])


def fit_loglog(sizes: np.ndarray, gains: np.ndarray,
               ci95: np.ndarray | None = None) -> dict[str, float] | None:
    """The log-log slope of gain against I (:func:`compare.stats.loglog_fit`, 95% Student-t
    CI on n − 2 degrees of freedom) over the gains resolved above 0 (gain > its CI half-width,
    when ``ci95`` is given; else gain > 0): a log of noise around 0 has no slope to fit. None
    with fewer than 3 such points."""
    keep = gains > (0.0 if ci95 is None else np.nan_to_num(np.asarray(ci95), nan=np.inf))
    if keep.sum() < 3:
        return None
    fit = loglog_fit(sizes[keep], gains[keep])
    return {"slope": fit.slope, "slope_ci95": fit.slope_ci95, "intercept": fit.intercept,
            "points": fit.points, "r2": fit.r2,
            "within_ci_of_minus_half": bool(abs(fit.slope + 0.5) <= fit.slope_ci95)}


def summarise(cells: list[dict[str, Any]], layouts: tuple[str, ...]) -> dict[str, Any]:
    """Per layout: the best deviation's own and swarm gains over I and the log-log slopes."""
    out = {}
    for layout in layouts:
        rows = sorted((c for c in cells if c["layout"] == layout), key=lambda c: c["num_uavs"])
        sizes = np.array([c["num_uavs"] for c in rows], dtype=float)
        best = [best_deviation(c) for c in rows]
        own = np.array([b[1] for b in best])
        own_ci = np.array([b[2] for b in best])
        chosen = [(c["hand"][b[0]] if b[0] != "learned" else c["learned_mean"])
                  for c, b in zip(rows, best, strict=True)]
        swarm = np.array([g["swarm_gain"] for g in chosen])
        swarm_ci = np.array([g["swarm_gain_ci95"] for g in chosen])
        fits = {"best_own": fit_loglog(sizes, own, own_ci),
                "best_swarm": fit_loglog(sizes, swarm, swarm_ci)}
        motion = [best_motion_only(c) for c in rows]
        if motion and all(m is not None for m in motion):
            fits["motion_own"] = fit_loglog(sizes, np.array([m[1] for m in motion]),
                                            np.array([m[2] for m in motion]))
        learned = [c["learned_mean"] for c in rows]
        has = np.array([m is not None for m in learned], dtype=bool)
        if has.any():
            fits["learned_own"] = fit_loglog(
                sizes[has], np.array([m["own_gain"] for m in learned if m is not None]),
                np.array([m["own_gain_ci95"] for m in learned if m is not None]))
        out[layout] = {"sizes": sizes.astype(int).tolist(), "best": [b[0] for b in best],
                       "best_own_gain": own.tolist(),
                       "best_own_gain_ci95": [b[2] for b in best],
                       "best_swarm_gain": swarm.tolist(), "fits": fits,
                       "motion_only": motion}
    return out


def slope_text(fit: dict[str, float] | None) -> str:
    """A fit as 'slope ± CI (points, R²)' for the report page."""
    if fit is None:
        return "not fitted (fewer than 3 gains resolved above 0)"
    return (f"{fit['slope']:+.2f} ± {fit['slope_ci95']:.2f} ({fit['points']} points,"
            f" R² {fit['r2']:.2f})")


def ci_text(value: float, half: float, digits: int = 4) -> str:
    """Mean ± CI half-width as text (the mean alone when the CI is undefined)."""
    return f"{value:+.{digits}f} ± {half:.{digits}f}" if math.isfinite(half) else \
        f"{value:+.{digits}f}"
