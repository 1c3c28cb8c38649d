"""Figures: the one convention every figure of the package is finished with
(:func:`subplots` to draw, :func:`save_figure` to write: :data:`DPI` dots per inch), and the
figures of ``solve-mfg``.

Figures are drawn on :class:`matplotlib.figure.Figure` objects, not through pyplot: writing a
PNG then needs no GUI backend, and importing the package never switches the backend of a
notebook or a script that shows figures itself.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from matplotlib.figure import Figure

if TYPE_CHECKING:  # the solver is not needed to draw rl/'s and compare/'s figures
    from mfg.nash import Problem, Solution

DPI = 120  # every PNG the package writes


def subplots(nrows: int = 1, ncols: int = 1, *, squeeze: bool = True, **figure_kw: Any
             ) -> tuple[Figure, Any]:
    """A figure and its axes, as ``matplotlib.pyplot.subplots`` returns them, without pyplot
    (``figure_kw`` go to :class:`~matplotlib.figure.Figure`: figsize, constrained_layout)."""
    fig = Figure(**figure_kw)
    return fig, fig.subplots(nrows, ncols, squeeze=squeeze)


def save_figure(fig: Figure, path: str | Path) -> None:
    """Write the figure as a PNG at :data:`DPI` (the one figure-finishing step)."""
    fig.savefig(path, dpi=DPI)


def plain_log_ticks(ax: Any, values: Any, axis: str = "x") -> None:
    """A log axis ticked at ``values`` themselves, written as plain numbers (5, 10, 30, not
    5x10^0, 10^1, 3x10^1), without minor tick labels."""
    from matplotlib.ticker import FixedLocator, NullFormatter, NullLocator, ScalarFormatter

    target = ax.xaxis if axis == "x" else ax.yaxis
    (ax.set_xscale if axis == "x" else ax.set_yscale)("log")
    target.set_major_locator(FixedLocator(sorted({float(v) for v in values})))
    target.set_major_formatter(ScalarFormatter())
    target.set_minor_locator(NullLocator())
    target.set_minor_formatter(NullFormatter())


def integer_ticks(ax: Any, axis: str = "x") -> None:
    """Ticks at whole numbers only (iterations, counts: no 1.5th iteration)."""
    from matplotlib.ticker import MaxNLocator

    (ax.xaxis if axis == "x" else ax.yaxis).set_major_locator(MaxNLocator(integer=True))


def label_colorbar(fig: Figure, image: Any, ax: Any, label: str) -> None:
    """A colour bar beside ``ax`` that says what its colours measure, with units."""
    fig.colorbar(image, ax=ax, shrink=0.8).set_label(label)


def label_map_axes(ax: Any) -> None:
    """The axes of a map of the area: positions in metres."""
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")


def coinciding(curves: dict[str, Any], rtol: float = 1e-9) -> list[tuple[str, str]]:
    """The pairs of ``curves`` (label -> values) whose values are the same: drawn one over
    the other, only the last would show, so the figure must say so."""
    names = list(curves)
    pairs = []
    for i, a in enumerate(names):
        for b in names[i + 1:]:
            x, y = np.asarray(curves[a], dtype=float), np.asarray(curves[b], dtype=float)
            if x.shape == y.shape and np.allclose(x, y, rtol=rtol, atol=0.0, equal_nan=True):
                pairs.append((a, b))
    return pairs


def note_coinciding(ax: Any, curves: dict[str, Any]) -> list[tuple[str, str]]:
    """Write on the axes which curves coincide (identical values, one hides the other);
    returns the pairs."""
    pairs = coinciding(curves)
    if pairs:
        text = "; ".join(f"{a} and {b} coincide (identical values)" for a, b in pairs)
        ax.text(0.01, 0.01, text, transform=ax.transAxes, fontsize=7, va="bottom",
                ha="left", bbox={"facecolor": "white", "alpha": 0.8, "lw": 0})
    return pairs


def density_scale(m: np.ndarray, ks: np.ndarray) -> float:
    """One colour-scale top for the density snapshots ``m[ks]`` (their largest value)."""
    return float(m[ks].max())


def speed_scale(vx: np.ndarray, vy: np.ndarray, ks: np.ndarray) -> float:
    """The colour-scale top of the velocity figure: the fastest speed in the frames shown
    (a tiny positive floor for a swarm at rest)."""
    return max(float(np.hypot(vx[ks], vy[ks]).max()), 1e-9)


def write_figures(out: Path, problem: Problem, sols: dict[str, Solution], hover: dict,
                  hover_aoi: np.ndarray) -> None:
    """The figures a person looks at first: density snapshots with the sensors and the
    velocity field of each mode, AoI over time beside hovering UAVs, the convergence history."""
    g, sensors, L = problem.grid, problem.ages.sensors, problem.scenario.area
    ext = (0.0, L, 0.0, L)
    for mode, sol in sols.items():
        ks = np.linspace(0, problem.steps, 4).round().astype(int)
        fig, axes = subplots(1, 4, figsize=(16, 4.2), constrained_layout=True)
        dmax = density_scale(sol.flow.m, ks) * L * L  # one scale: the snapshots compare by eye
        for ax, k in zip(axes, ks, strict=True):
            im = ax.imshow(sol.flow.m[k].T * L * L, origin="lower", extent=ext, cmap="viridis",
                           vmin=0, vmax=dmax)
            ax.scatter(sensors[:, 0], sensors[:, 1], s=8, c="w", edgecolors="k", lw=0.3)
            ax.set_title(f"{mode}: density x L^2, t = {problem.times[k]:.0f} s")
            fig.colorbar(im, ax=ax, shrink=0.8)
        save_figure(fig, out / f"density_{mode}.png")

        fig, axes = subplots(1, 3, figsize=(15, 4.6), constrained_layout=True)
        X, Y = g.centres
        stride = max(1, g.n // 16)
        kv = np.linspace(0, problem.steps - 1, 3).round().astype(int)
        vtop = speed_scale(sol.vx, sol.vy, kv)  # the data's fastest speed, not v_max
        for ax, k in zip(axes, kv, strict=True):
            speed = np.hypot(sol.vx[k], sol.vy[k])
            im = ax.imshow(speed.T, origin="lower", extent=ext, cmap="magma", vmin=0,
                           vmax=vtop)
            sl = np.s_[::stride, ::stride]
            # an arrow at the fastest speed shown spans the distance between two arrows
            ax.quiver(X[sl], Y[sl], sol.vx[k][sl], sol.vy[k][sl], color="c", angles="xy",
                      scale_units="xy", scale=vtop / (stride * g.h))
            ax.scatter(sensors[:, 0], sensors[:, 1], s=6, c="w", edgecolors="k", lw=0.3)
            ax.set_title(f"{mode}: optimal velocity (m/s), t = {problem.times[k]:.0f} s")
            fig.colorbar(im, ax=ax, shrink=0.8)
        save_figure(fig, out / f"velocity_{mode}.png")

    fig, ax = subplots(figsize=(7, 4.5), constrained_layout=True)
    ax.plot(problem.times, hover_aoi.mean(axis=1), "k:",
            label=f"hovering (avg {hover['social_cost']:.3g} s)")
    for mode, sol in sols.items():
        ax.plot(problem.times, sol.aoi.mean(axis=1),
                label=f"{mode} mean (avg {sol.metrics['social_cost']:.3g} s)")
        ax.plot(problem.times, sol.aoi.max(axis=1), "--", lw=0.8, label=f"{mode} max")
    ax.set_xlabel("t (s)")
    ax.set_ylabel("expected AoI (s)")
    ax.legend()
    save_figure(fig, out / "aoi.png")

    fig, ax = subplots(figsize=(7, 4.5), constrained_layout=True)
    for mode, sol in sols.items():
        it = [r["iteration"] for r in sol.history]
        ax.semilogy(it, [max(r["relative_exploitability"], 1e-300) for r in sol.history],
                    label=f"{mode}: exploitability / first")
        ax.semilogy(it, [r["fpk_residual"] for r in sol.history], "--",
                    label=f"{mode}: FPK residual (L1)")
        ax.semilogy(it[1:], [r["hjb_residual"] for r in sol.history[1:]], ":",
                    label=f"{mode}: HJB residual (rel.)")
    ax.axhline(problem.config.rtol, color="gray", lw=0.8)
    ax.set_xlabel("outer iteration")
    ax.legend()
    save_figure(fig, out / "convergence.png")
