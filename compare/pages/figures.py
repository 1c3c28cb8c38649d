"""The report's figures and tables, one renderer per experiment kind.

A renderer takes the experiment, the rows of its finished cells (:class:`CellResult`) and an
output folder; it writes PNG and CSV files there and returns Markdown that shows them. Renderers
only read what the cells wrote: their summaries, training metrics, solutions and the records of
the simulations a page needs (:mod:`compare.simulations`, run as the cells' last command); the
statistics come from :mod:`compare.stats`, the figure convention from :mod:`compare.plots`.
"""

from __future__ import annotations

import csv
import io
import itertools
import math
from collections import defaultdict
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from compare.evaluation.page_records import (
    CONSISTENCY,
    FLOOR,
    POSITIONS,
    TRAJECTORY,
    cell_configs,
    pde_per_slot,
    read_record,
)
from compare.experiments import Experiment
from compare.plots import (
    FIGSIZE,
    LEGEND_SIZE,
    PANEL_TITLE_SIZE,
    TITLE_SIZE,
    dress,
    finish,
    plot_seed_curves,
    wrapped_title,
)
from compare.stats import loglog_fit, mean_ci95
from mfg.plots import (
    MARKERS,
    dodge,
    label_map_axes,
    note_coinciding,
    save_figure,
    subplots,
)


@dataclass(frozen=True)
class CellResult:
    """A finished cell: what it ran and what its folder holds."""

    method: str
    settings: dict[str, Any]
    seed: int
    folder: Path
    summary: dict[str, Any]

    @property
    def run(self) -> Path:
        """The cell's ``train-rl``-style results folder (``run/``)."""
        return self.folder / "run"

    @property
    def solution(self) -> Path:
        """The cell's ``solve-mfg`` folder (``solution/``, mfg cells only)."""
        return self.folder / "solution"


def _csv_text(header: list[str], rows: list[list[Any]]) -> str:
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(header)
    w.writerows(rows)
    return buf.getvalue()


def _md_table(header: list[str], rows: list[list[Any]]) -> str:
    md = "| " + " | ".join(header) + " |\n|" + "---|" * len(header) + "\n"
    return md + "".join("| " + " | ".join(str(c) for c in row) + " |\n" for row in rows)


def _write_table(out: Path, exp: Experiment, header: list[str], rows: list[list[Any]],
                 suffix: str = "") -> str:
    """The table as ``NAME{suffix}.csv`` beside the report, and as Markdown."""
    (out / f"{exp.name}{suffix}.csv").write_text(_csv_text(header, rows))
    return _md_table(header, rows)


AXIS_NAMES = {"num_uavs": "number of UAVs I", "num_sensors": "number of sensors J"}


def _fmt(m: float, h: float) -> str:
    return f"{m:.2f}" if not math.isfinite(h) else f"{m:.2f} ± {h:.2f}"


def aggregate(rows: list[CellResult], key: Callable[[CellResult], Any]
              ) -> dict[Any, tuple[float, float, int]]:
    """Mean ± 95% CI of the evaluated average AoI per group: over seeds when there are several,
    else the single run's CI over its evaluation episodes."""
    groups: dict[Any, list[CellResult]] = defaultdict(list)
    for r in rows:
        groups[key(r)].append(r)
    out = {}
    for k, rs in groups.items():
        vals = np.array([r.summary["avg_aoi_mean"] for r in rs])
        m, h = mean_ci95(vals)
        if len(rs) == 1:
            h = rs[0].summary.get("avg_aoi_ci95") or math.nan
        out[k] = (m, h, len(rs))
    return out


def render_aoi_vs(exp: Experiment, rows: list[CellResult], out: Path) -> str:
    """Average AoI against one grid key, one line per method (paper Figs. 3a and 3b)."""
    x = exp.x
    agg = aggregate(rows, lambda r: (r.method, r.settings[x]))
    methods = [m for m in exp.methods if any(k[0] == m for k in agg)]
    xs = sorted({k[1] for k in agg})
    save_figure(aoi_vs_figure(exp, agg, methods, xs), out / f"{exp.name}.png")
    table = [[m, v, *agg[(m, v)]] for m in methods for v in xs if (m, v) in agg]
    (out / f"{exp.name}.csv").write_text(_csv_text(["method", x, "avg_aoi_mean", "ci95",
                                                    "seeds"], table))
    pivot = [[v, *(_fmt(*agg[(m, v)][:2]) if (m, v) in agg else "–" for m in methods)]
             for v in xs]
    md = _md_table([x, *methods], pivot)
    return f"![{exp.name}]({exp.name}.png)\n\nAverage AoI [s], mean ± 95% CI:\n\n{md}"


def aoi_vs_figure(exp: Experiment, agg: dict[Any, tuple[float, float, int]],
                  methods: list[str], xs: list[Any]):
    """One line per method of the mean AoI against ``exp.x`` with its 95% CI, the CI's lower
    end clipped at 0 (an AoI is never negative; a few episodes' CI may reach below it)."""
    fig, ax = subplots(figsize=FIGSIZE)
    means = {}
    for k, m in enumerate(methods):
        pts = [(v, *agg[(m, v)][:2]) for v in xs if (m, v) in agg]
        xv, mv, hv = (np.array(c, dtype=float) for c in zip(*pts, strict=True))
        means[m] = mv
        half = np.nan_to_num(hv)
        # side by side at each x, each its own marker: no point hides under another's
        ax.errorbar(dodge(xv, k, len(methods)), mv, yerr=[np.minimum(half, mv), half],
                    marker=MARKERS[k % len(MARKERS)], capsize=3, label=m)
    if len({len(v) for v in means.values()}) == 1:
        note_coinciding(ax, means, "s")
    ax.set_xticks(xs, [str(v) for v in xs])  # the grid's values, not 2.5 UAVs
    dress(fig, ax, exp.title, AXIS_NAMES.get(exp.x, exp.x),
          "average AoI [s] (mean ± 95% CI, clipped at 0)")
    return fig


def _learning_rows(r: CellResult) -> list[dict[str, str]] | None:
    path = r.run / "metrics.csv"
    if not path.is_file():
        return None
    return list(csv.DictReader(path.read_text().splitlines()))


def render_learning_curves(exp: Experiment, rows: list[CellResult], out: Path) -> str:
    """Training AoI per episode over seeds (paper Figs. 4 and 6), drawn as every Fig. 4 is
    (:func:`compare.plots.plot_seed_curves`: median over seeds, IQR and min-max bands); the
    table gives the seeds' mean over the first and the last 10% of the updates."""
    curves: dict[str, list[list[tuple[float, float]]]] = defaultdict(list)
    for r in rows:
        data = _learning_rows(r)
        if not data:
            continue
        col = "avg_aoi" if "avg_aoi" in data[0] else "cost"
        # One row per update; its "episode" column counts the training episodes so far.
        label = r.method + "".join(f", {k}={v}" for k, v in sorted(r.settings.items())
                                   if k in _varied(exp))
        curves[label].append([(float(d.get("episode", i + 1)), float(d[col]))
                              for i, d in enumerate(data)])
    if not curves:
        return "No learner cell of this experiment wrote training metrics.\n"
    fig, ax = subplots(figsize=FIGSIZE)
    table = []
    for label, runs in curves.items():
        plot_seed_curves(ax, runs, label)
        n = min(len(c) for c in runs)
        mean = np.mean([[v for _, v in c[:n]] for c in runs], axis=0)
        k = max(1, n // 10)
        table.append([label, int(runs[0][n - 1][0]), n, len(runs), f"{mean[:k].mean():.3f}",
                      f"{mean[-k:].mean():.3f}"])
    finish(fig, ax, exp.title, out / f"{exp.name}.png", "training episode",
           "average AoI of the episode [s]")
    header = ["run", "episodes", "updates", "seeds", "first_10pct_avg_aoi",
              "last_10pct_avg_aoi"]
    return f"![{exp.name}]({exp.name}.png)\n\n{_write_table(out, exp, header, table)}"


def _varied(exp: Experiment) -> set[str]:
    return {k for k, _ in exp.grid}


def render_trajectories(exp: Experiment, rows: list[CellResult], out: Path) -> str:
    """One seeded episode per cell (first seed), every UAV's path over the sensors (Fig. 5),
    from each cell's ``records/trajectory.npz`` (:mod:`compare.simulations`)."""
    if not rows:
        return "No finished cell.\n"
    first = min(x.seed for x in rows)
    cells = {(r.method, tuple(sorted(r.settings.items()))): r for r in rows if r.seed == first}
    methods = [m for m in exp.methods if any(k[0] == m for k in cells)]
    points = sorted({k[1] for k in cells})
    fig, axes = subplots(len(methods), len(points), squeeze=False,
                         figsize=(3.4 * len(points), 3.5 * len(methods)))
    missing = []
    for (row, m), (col, pt) in itertools.product(enumerate(methods), enumerate(points)):
        ax, r = axes[row, col], cells.get((m, pt))
        record = None if r is None else read_record(r.folder, TRAJECTORY)
        if record is None:
            if r is not None:
                missing.append(r.folder.name)
            ax.set_axis_off()
            continue
        reach = _draw_paths(ax, record)
        label = ", ".join(f"{k}={v}" for k, v in pt if k in _varied(exp))
        ax.set_title(f"{m}" + (f", {label}" if label else "") + "\nfrom the start:"
                     f" median {np.median(reach):.0f} m, max {reach.max():.0f} m",
                     fontsize=PANEL_TITLE_SIZE)
    handles, labels = next((a.get_legend_handles_labels() for a in axes.ravel()
                            if a.get_legend_handles_labels()[0]), ([], []))
    # legend below the panels and the title wrapped to the figure's width (one column is
    # narrow): nothing cropped
    fig.legend(handles, labels, loc="lower center", ncol=max(1, min(len(labels), 2 * len(points))),
               fontsize=LEGEND_SIZE)
    fig.suptitle(wrapped_title(exp.title, fig.get_figwidth()), fontsize=TITLE_SIZE)
    fig.tight_layout(rect=(0, 0.07 if len(points) == 1 else 0.04, 1, 1))
    save_figure(fig, out / f"{exp.name}.png")
    return (f"![{exp.name}]({exp.name}.png)\n\nOne seeded episode per panel: grey squares"
            " are sensors, lines the UAVs' paths (one colour each) from a black dot at the start to"
            " an arrow head at the end; each panel's title says how far the UAVs got from their"
            " starts (median and max over the UAVs). Where a link succeeds out to ~250 m, as"
            " here, moving barely pays: short paths are the result, not a drawing fault.\n"
            + _missing(missing))


def _draw_paths(ax, record: dict[str, np.ndarray]) -> np.ndarray:
    """A trajectory record on a map of the field: the sensors in light grey under every UAV's
    path (a thick line of its own colour from a black dot at its start, an arrow head at its
    end). The UAVs of these scenarios stay within ~100 m of their starts (a link succeeds out
    to ~250 m): thin lines under start and end markers did not show. Returns how far each
    UAV got from its start [m]."""
    path, sensors, area = record["path"], record["sensors"], float(record["area"])
    ax.scatter(sensors[:, 0], sensors[:, 1], s=6, c="0.72", marker="s", label="sensors",
               zorder=1)
    for i in range(path.shape[1]):
        line, = ax.plot(path[:, i, 0], path[:, i, 1], lw=2.4, color=f"C{i % 10}",
                        solid_capstyle="round", zorder=3,
                        label="UAV paths (one colour each)" if i == 0 else None)
        if np.linalg.norm(path[-1, i] - path[-2, i]) > 0:  # which way it went at the end
            ax.annotate("", xy=path[-1, i], xytext=path[-2, i], zorder=4,
                        arrowprops={"arrowstyle": "-|>", "color": line.get_color(),
                                    "lw": 0, "mutation_scale": 9, "shrinkA": 0,
                                    "shrinkB": 0})
    ax.scatter(path[0, :, 0], path[0, :, 1], s=5, c="k", label="UAV starts", zorder=5)
    ax.set_xlim(0, area)
    ax.set_ylim(0, area)
    ax.set_aspect("equal")
    label_map_axes(ax)
    return np.linalg.norm(path - path[0], axis=-1).max(axis=0)


def _missing(keys: list[str]) -> str:
    """The page's note on finished cells that hold no record of its figure (cells run before
    the experiment asked for it): rerun them to draw them."""
    if not keys:
        return ""
    return (f"\n{len(keys)} finished cells hold no record of this figure (run before it asked"
            f" for one; remove their folders and rerun to draw them): {', '.join(keys)}.\n")


def render_price_of_anarchy(exp: Experiment, rows: list[CellResult], out: Path) -> str:
    """Nash against cooperative social cost from each mfg cell's solve-mfg --mode both."""
    import json

    table = []
    for r in rows:
        if r.method != "mfg":
            continue
        s = json.loads((r.solution / "summary.json").read_text())
        label = ", ".join(f"{k}={v}" for k, v in sorted(r.settings.items()) if k in _varied(exp))
        sc = s.get("social_cost", {})
        table.append([label or "default", r.seed, f"{sc.get('nash', math.nan):.4f}",
                      f"{sc.get('cooperative', math.nan):.4f}",
                      f"{s.get('price_of_anarchy', math.nan):.5f}"])
    header = ["setting", "seed", "nash_social_cost", "cooperative_social_cost",
              "price_of_anarchy"]
    return _write_table(out, exp, header, table)


def render_density(exp: Experiment, rows: list[CellResult], out: Path) -> str:
    """Each method's simulated density (its cell's ``records/positions.npz``) against the PDE
    of the same scenario and seed (the mfg cell's solution), W1 per slot beside the mfg cell's
    sampling floor (``records/floor.npz``)."""
    from compare.evaluation.density import positions_density
    from compare.evaluation.metrics import distances_over_time
    from mfg.solution_file import load_solution

    sols = {(tuple(sorted(r.settings.items())), r.seed): r for r in rows if r.method == "mfg"}
    fig, ax = subplots(figsize=FIGSIZE)
    table, missing = [], []
    curves: dict[str, np.ndarray] = {}
    for r in rows:
        ref = sols.get((tuple(sorted(r.settings.items())), r.seed))
        if ref is None:
            continue
        positions, floor = read_record(r.folder, POSITIONS), read_record(ref.folder, FLOOR)
        if positions is None or floor is None:
            missing.append(r.folder.name)
            continue
        sol = load_solution(ref.solution)
        scenario = cell_configs(ref.folder)[0]  # the same settings and seed as r's
        pde = pde_per_slot(sol, scenario.episode_slots)
        sim = positions_density(positions["positions"], len(sol.x), scenario.area)
        _, w1 = distances_over_time(sim, pde, scenario.area)
        t = np.arange(len(w1)) * scenario.slot
        label = f"{r.method} (seed {r.seed})"
        curves[label] = w1
        k = len(curves) - 1
        ax.plot(t, w1, marker=MARKERS[k % len(MARKERS)], markevery=(k, max(1, len(t) // 8)),
                ms=4, ls=("-", "--", "-.", ":")[k % 4], label=label)
        table.append([r.method, r.seed, f"{w1.mean():.1f}", f"{w1.max():.1f}",
                      f"{floor['w1'].mean():.1f}"])
    if not table:
        return ("No method has an mfg solution of the same scenario to compare with.\n"
                + _missing(missing))
    ax.plot(t, floor["w1"], "k--", label="sampling floor")
    # e.g. two policies that both hover: one line hides
    note_coinciding(ax, curves, "m")
    finish(fig, ax, exp.title, out / f"{exp.name}.png", "time [s]", "W1 to the PDE density [m]")
    header = ["method", "seed", "w1_mean_m", "w1_max_m", "w1_sampling_floor_m"]
    return (f"![{exp.name}]({exp.name}.png)\n\n{_write_table(out, exp, header, table)}"
            + _missing(missing))


def _consistency_records(rows: list[CellResult]) -> tuple[list[tuple[int, dict]], list[str]]:
    """(seed, record) of every mfg cell with a ``records/consistency.json``, and the keys of
    those without one."""
    found, missing = [], []
    for r in rows:
        if r.method != "mfg":
            continue
        record = read_record(r.folder, CONSISTENCY)
        if record is None:
            missing.append(r.folder.name)
        else:
            found.append((r.seed, record))
    return found, missing


# The consistency page's two figures, each its own title (both once carried the page's)
DENSITY_CHECK_TITLE = ("Density: the swarm flying v* against the PDE's final density, RMS"
                       " error as the swarm grows")
AOI_CHECK_TITLE = ("Average AoI: simulator against the PDE as the swarm grows, I x polling"
                   " capacity fixed")


def render_consistency(exp: Experiment, rows: list[CellResult], out: Path) -> str:
    """Swarms flying the solved v*: final-density error against the PDE per swarm size, and
    the average-AoI gap between simulator and PDE as the swarm grows at constant I x capacity
    (each mfg cell's ``records/consistency.json``)."""
    records, missing = _consistency_records(rows)
    if not records:
        return "No mfg cell with a consistency record.\n" + _missing(missing)
    fig, ax = subplots(figsize=FIGSIZE)
    table = []
    for seed, record in records:
        sizes = record["sizes"]
        err = [x["rms_error"] for x in record["density_error"]]
        slope = loglog_fit(sizes, err).slope
        ax.loglog(sizes, err, "o-", label=f"seed {seed}: slope {slope:.2f}")
        table.append([seed, *(f"{e:.4f}" for e in err), f"{slope:.3f}"])
    ax.loglog(sizes, err[0] * (np.array(sizes) / sizes[0]) ** -0.5, "k--", label="I^(-1/2)")
    finish(fig, ax, DENSITY_CHECK_TITLE, out / f"{exp.name}.png", "UAVs I",
           "RMS error of final 4x4 cell masses")
    header = ["seed", *(f"I={s}" for s in sizes), "slope"]
    density = f"![{exp.name}]({exp.name}.png)\n\n{_write_table(out, exp, header, table)}"
    return density + _missing(missing) + "\n" + render_aoi_gap(exp, records, out)


def render_aoi_gap(exp: Experiment, records: list[tuple[int, dict]], out: Path) -> str:
    """Simulator against PDE average AoI for I = I_ref, 10 I_ref, 100 I_ref UAVs with polling
    capacity I_ref / I (:func:`compare.evaluation.consistency.aoi_gap_vs_swarm_size`), each size
    run for
    the budget's ``eval_episodes`` episodes; written as ``NAME_aoi.png`` and ``NAME_aoi.csv``."""
    fig, ax = subplots(figsize=FIGSIZE)
    table, skipped = [], []
    for seed, record in records:
        res = record["aoi_gap"]
        if res is None:
            skipped.append(seed)  # the check scales the capacity from 1 at I_ref
            continue
        xs = np.array([x["num_uavs"] for x in res], dtype=float)
        ax.errorbar(xs, [x["sim_aoi"] for x in res],
                    yerr=np.nan_to_num([x["sim_ci95"] for x in res]),
                    marker="o", capsize=3, label=f"simulator, seed {seed}")
        ax.plot(xs, [x["pde_aoi"] for x in res], "k--", label=f"PDE, seed {seed}")
        table += [[seed, x["num_uavs"], f"{x['poll_capacity']:.6g}", x["episodes"],
                   f"{x['sim_aoi']:.4f}", f"{x['sim_ci95']:.4f}", f"{x['pde_aoi']:.4f}",
                   f"{x['gap']:.4f}"] for x in res]
    if not table:
        return "No mfg cell with poll_capacity = 1 for the AoI check.\n"
    ax.set_xscale("log")
    finish(fig, ax, AOI_CHECK_TITLE, out / f"{exp.name}_aoi.png",
           "UAVs I (polling capacity I_ref / I)", "average AoI [s]")
    header = ["seed", "num_uavs", "poll_capacity", "episodes", "sim_avg_aoi", "sim_ci95",
              "pde_avg_aoi", "gap"]
    note = (f" (seeds {', '.join(map(str, skipped))} left out: poll_capacity != 1)"
            if skipped else "")
    return (f"Average AoI, simulator (mean ± 95% CI over episodes, polling by the PDE's"
            f" expected-age rule) against the PDE, with I x capacity fixed{note}:\n\n"
            f"![{exp.name}_aoi]({exp.name}_aoi.png)\n\n"
            f"{_write_table(out, exp, header, table, suffix='_aoi')}")


RENDERERS = {
    "aoi_vs": render_aoi_vs,
    "learning_curves": render_learning_curves,
    "trajectories": render_trajectories,
    "price_of_anarchy": render_price_of_anarchy,
    "density": render_density,
    "consistency": render_consistency,
}
