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
    """A colour bar beside ``ax`` (an axes or a list sharing one scale) that says what its
    colours measure, with units."""
    fig.colorbar(image, ax=ax, shrink=0.8).set_label(label)


def label_map_axes(ax: Any) -> None:
    """The axes of a map of the area: positions in metres."""
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")


def coinciding(curves: dict[str, Any], tol: float = 0.0, log: bool = False
               ) -> list[tuple[str, str, float]]:
    """The pairs of ``curves`` (label -> values) that differ nowhere by more than ``tol``
    (``log``: in decades, as a log axis draws them), with their largest difference in the
    values' own units: drawn one over the other, only the last would show."""
    names = list(curves)
    pairs = []
    for i, a in enumerate(names):
        for b in names[i + 1:]:
            x, y = np.asarray(curves[a], dtype=float), np.asarray(curves[b], dtype=float)
            if x.shape == y.shape and x.size:
                with np.errstate(divide="ignore", invalid="ignore"):
                    d = np.log10(x) - np.log10(y) if log else x - y
                drawn = float(np.nanmax(np.abs(d))) if np.isfinite(d).any() else 0.0
                if drawn <= tol:
                    gap = float(np.nanmax(np.abs(x - y))) if np.isfinite(x - y).any() else 0.0
                    pairs.append((a, b, gap))
    return pairs


def note_coinciding(ax: Any, curves: dict[str, Any], unit: str = "",
                    fraction: float = 0.01, below: bool = True) -> list[tuple[str, str, float]]:
    """Say on the figure which curves coincide: identical, or closer everywhere than
    ``fraction`` of the axis height (about a line's width: one hides the other; on a log
    axis, of its height in decades). Call it after everything is drawn (the height is the
    axis's limits then). The note goes under the x label (the figure's constrained or tight
    layout makes room), where it covers no data: inside the axes' lower-left corner
    (``below=False``) it hid the lowest curves of Fig. 3a/3b, of the seeds pages' training
    curves and of the density page's sampling floor. Returns the pairs (label, label, largest
    difference)."""
    low, high = ax.get_ylim()
    log = ax.get_yscale() == "log"
    span = abs(np.log10(high) - np.log10(low)) if log else (
        abs(high - low) if ax.get_yscale() == "linear" else 0.0)  # another scale: identical
    pairs = coinciding(curves, fraction * span, log=log)
    if pairs:
        text = "\n".join(f"{a} and {b} coincide ("
                         + ("identical values" if gap == 0 else f"differ by at most {gap:.2g}"
                            f"{' ' + unit if unit else ''}") + ")" for a, b, gap in pairs)
        if below:
            # from the axes' left edge, just under the x label (whatever its size)
            ax.annotate(text, xy=(0.0, 0.0), xycoords=("axes fraction", ax.xaxis.label),
                        xytext=(0, -3), textcoords="offset points", fontsize=7, va="top",
                        ha="left")
        else:
            ax.text(0.01, 0.01, text, transform=ax.transAxes, fontsize=7, va="bottom",
                    ha="left", bbox={"facecolor": "white", "alpha": 0.85, "lw": 0})
    return pairs


MARKERS = "osD^v<>ph*"  # one per line of a figure, so that lines drawn over each other still show


def dodge(x: Any, index: int, count: int, log: bool = False, share: float = 0.1) -> Any:
    """``x`` shifted for the ``index``-th of ``count`` series, centred on the true x, by
    ``share`` of the smallest gap between the x values per series (in decades on a log
    axis): points at the same x side by side instead of one hiding another, still nearer
    their own x than any other."""
    x = np.asarray(x, dtype=float)
    where = np.log10(x) if log else x
    gaps = np.diff(np.unique(where))
    gap = float(gaps.min()) if gaps.size else (0.3 if log else max(abs(float(x.max())), 1.0))
    shift = (index - (count - 1) / 2) * share * gap
    return 10.0 ** (where + shift) if log else x + shift


def density_range(m: np.ndarray, ks: np.ndarray) -> tuple[float, float]:
    """One colour scale for the density snapshots ``m[ks]``: their smallest and largest value
    (a scale from 0 washed a density within 20% of uniform out to one colour), widened by 1%
    where every value is the same."""
    lo, hi = float(m[ks].min()), float(m[ks].max())
    if hi > lo:
        return lo, hi
    pad = 0.01 * abs(hi) or 1e-12
    return lo - pad, hi + pad


def speed_scale(vx: np.ndarray, vy: np.ndarray, ks: np.ndarray) -> float:
    """The colour-scale top of the velocity figure: the fastest speed in the frames shown
    (a tiny positive floor for a swarm at rest)."""
    return max(float(np.hypot(vx[ks], vy[ks]).max()), 1e-9)


def arrow_speed(vx: np.ndarray, vy: np.ndarray, ks: np.ndarray, quantile: float = 0.95
                ) -> float:
    """The speed an arrow one arrow spacing long stands for: the ``quantile`` of the speeds of
    the cells that move (faster than 1% of the fastest) in the frames shown. Scaled to the
    fastest cell alone, the rest of the field's arrows shrank to dots."""
    speed = np.hypot(vx[ks], vy[ks])
    top = speed_scale(vx, vy, ks)
    moving = speed[speed > 0.01 * top]
    return max(float(np.quantile(moving, quantile)), 1e-9) if moving.size else top


DENSITY_LABEL = "UAV density m·L² (1 = uniform)"
SPEED_LABEL = "speed |v*| [m/s]"
STILL = 0.1  # a velocity panel whose fastest speed is below this share of the scale looks black


def write_figures(out: Path, problem: Problem, sols: dict[str, Solution], hover: dict,
                  hover_aoi: np.ndarray) -> None:
    """The figures a person looks at first: density snapshots with the sensors and the
    velocity field of each mode, AoI over time beside hovering UAVs, the convergence history."""
    for mode, sol in sols.items():
        _density_figure(out / f"density_{mode}.png", problem, mode, sol)
        _velocity_figure(out / f"velocity_{mode}.png", problem, mode, sol)
    _aoi_figure(out / "aoi.png", problem, sols, hover, hover_aoi)
    _convergence_figure(out / "convergence.png", problem, sols)


def _sensors(ax: Any, sensors: np.ndarray, size: float = 8) -> None:
    ax.scatter(sensors[:, 0], sensors[:, 1], s=size, c="w", edgecolors="k", lw=0.3,
               label="sensors")


def _density_figure(path: Path, problem: Problem, mode: str, sol: Solution) -> None:
    save_figure(density_figure(sol.flow.m, problem.times, problem.ages.sensors,
                               problem.scenario.area, mode), path)


def density_figure(m: np.ndarray, times: np.ndarray, sensors: np.ndarray, area: float,
                   mode: str) -> Figure:
    """The density ``m`` (steps + 1, n, n) × L² at four evenly spaced times, on one colour
    scale spanning the values shown (:func:`density_range`), with the sensors."""
    L = area
    ks = np.linspace(0, len(times) - 1, 4).round().astype(int)
    fig, axes = subplots(1, 4, figsize=(16, 4.6), constrained_layout=True)
    lo, hi = (v * L * L for v in density_range(m, ks))  # one scale: the snapshots compare
    for ax, k in zip(axes, ks, strict=True):
        im = ax.imshow(m[k].T * L * L, origin="lower", extent=(0.0, L, 0.0, L),
                       cmap="viridis", vmin=lo, vmax=hi)
        _sensors(ax, sensors)
        ax.set_title(f"t = {times[k]:.0f} s")
        label_map_axes(ax)
    label_colorbar(fig, im, list(axes), DENSITY_LABEL)  # one scale for every snapshot
    axes[0].legend(loc="upper right", fontsize=7)
    fig.suptitle(f"{mode}: UAV density, colours from the lowest ({lo:.2f}) to the highest"
                 f" ({hi:.2f}) value shown (1 = uniform)")
    return fig


def _velocity_figure(path: Path, problem: Problem, mode: str, sol: Solution) -> None:
    g = problem.grid
    save_figure(velocity_figure(sol.vx, sol.vy, g.h, problem.times, problem.ages.sensors,
                                problem.scenario.area, mode), path)


def velocity_figure(vx: np.ndarray, vy: np.ndarray, h: float, times: np.ndarray,
                    sensors: np.ndarray, area: float, mode: str) -> Figure:
    """Speed (colour, from 0 to the fastest shown) and direction (arrows) of v* (steps, n, n)
    at three times. Arrows are drawn to the field's own speeds (:func:`arrow_speed`: an arrow
    one spacing long is the 95th percentile of the moving cells' speeds, said in the title).
    A panel where v* is ~0 (near the horizon nothing is gained by moving) says so instead of
    showing a black square without a word."""
    L, n = area, vx.shape[1]
    fig, axes = subplots(1, 3, figsize=(15, 5.0), constrained_layout=True)
    X, Y = np.meshgrid((np.arange(n) + 0.5) * h, (np.arange(n) + 0.5) * h, indexing="ij")
    stride = max(1, n // 16)
    kv = np.linspace(0, len(vx) - 1, 3).round().astype(int)
    vtop = speed_scale(vx, vy, kv)  # the data's fastest speed, not v_max
    unit = arrow_speed(vx, vy, kv)
    for ax, k in zip(axes, kv, strict=True):
        speed = np.hypot(vx[k], vy[k])
        im = ax.imshow(speed.T, origin="lower", extent=(0.0, L, 0.0, L), cmap="magma", vmin=0,
                       vmax=vtop)
        sl = np.s_[::stride, ::stride]
        ax.quiver(X[sl], Y[sl], vx[k][sl], vy[k][sl], color="c", angles="xy",
                  scale_units="xy", scale=unit / (stride * h), width=0.006)
        _sensors(ax, sensors, 6)
        ax.set_title(f"t = {times[k]:.0f} s")
        if speed.max() < STILL * vtop:
            ax.text(0.5, 0.5, f"v* fades to 0 at the horizon T = {times[-1]:.0f} s:"
                    f"\nhere at most {speed.max():.2g} m/s ({speed.max() / vtop:.0%} of the"
                    " scale);\nas the episode ends, moving no longer pays",
                    transform=ax.transAxes, ha="center", va="center", fontsize=9, color="w")
        label_map_axes(ax)
    label_colorbar(fig, im, list(axes), SPEED_LABEL)  # one scale for every time
    fig.suptitle(f"{mode}: optimal velocity v*; an arrow as long as the spacing between arrows"
                 f" ({stride * h:.0f} m) is {unit:.2g} m/s (fastest shown {vtop:.2g} m/s)")
    return fig


def _aoi_figure(path: Path, problem: Problem, sols: dict[str, Solution], hover: dict,
                hover_aoi: np.ndarray) -> None:
    """Expected AoI over time: each mode's mean and max beside hovering UAVs. Lines differ in
    style and markers, and the figure says which of them coincide."""
    fig, ax = subplots(figsize=(7.5, 4.8), constrained_layout=True)
    means = {"hovering": hover_aoi.mean(axis=1)}  # every curve drawn, by its short name
    ax.plot(problem.times, means["hovering"], "k:", lw=2.5,
            label=f"hovering, mean (avg {hover['social_cost']:.3g} s)")
    styles = ("o-", "s--", "^-.")
    for (mode, sol), style in zip(sols.items(), styles, strict=False):
        means[f"{mode} mean"] = sol.aoi.mean(axis=1)
        line, = ax.plot(problem.times, means[f"{mode} mean"], style, ms=3, lw=1.2,
                        label=f"{mode}, mean (avg {sol.metrics['social_cost']:.3g} s)")
        means[f"{mode} max"] = sol.aoi.max(axis=1)
        ax.plot(problem.times, means[f"{mode} max"], style[1:] or "-", lw=0.8,
                color=line.get_color(), alpha=0.6, label=f"{mode}, max over sensors")
    ax.set_xlabel("t [s]")
    ax.set_ylabel("expected AoI [s]")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    note_coinciding(ax, means, "s")
    save_figure(fig, path)


def _convergence_figure(path: Path, problem: Problem, sols: dict[str, Solution]) -> None:
    """Each mode's exploitability (relative to the first) and residuals per outer iteration,
    with markers (a residual of one iteration is one point) and the tolerance in the legend."""
    fig, ax = subplots(figsize=(7.5, 4.8), constrained_layout=True)
    for mode, sol in sols.items():
        it = [r["iteration"] for r in sol.history]
        line, = ax.semilogy(it, [max(r["relative_exploitability"], 1e-300)
                                 for r in sol.history], "o-",
                            label=f"{mode}: exploitability / first")
        ax.semilogy(it, [r["fpk_residual"] for r in sol.history], "s--", ms=4,
                    color=line.get_color(), alpha=0.7, label=f"{mode}: FPK residual (L1)")
        ax.semilogy(it[1:], [r["hjb_residual"] for r in sol.history[1:]], "^:", ms=5,
                    color=line.get_color(), alpha=0.7, label=f"{mode}: HJB residual (rel.)")
    ax.axhline(problem.config.rtol, color="gray", lw=1, ls="--",
               label=f"tolerance (solver.rtol = {problem.config.rtol:g})")
    integer_ticks(ax)
    ax.set_xlabel("outer iteration")
    ax.set_ylabel("relative exploitability, residual (log)")
    ax.grid(alpha=0.3, which="major")
    ax.legend(fontsize=8)
    save_figure(fig, path)
