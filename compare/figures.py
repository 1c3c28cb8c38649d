"""The report's figures and tables, one renderer per experiment kind.

A renderer takes the experiment, the rows of its finished cells (:class:`CellResult`) and an
output folder; it writes PNG and CSV files there and returns Markdown that shows them.
"""

from __future__ import annotations

import csv
import io
import itertools
import math
import textwrap
from collections import defaultdict
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from compare.experiments import Experiment
from mfg.plots import (
    MARKERS,
    dodge,
    label_map_axes,
    note_coinciding,
    save_figure,
    subplots,
)
from rl.evaluate import mean_ci95
from rl.plots import centred_moving_average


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
TITLE_WIDTH = 62  # characters of a 10-point title that fit a single-panel figure


def _finish(fig, ax, exp: Experiment, out: Path, xlabel: str, ylabel: str,
            suffix: str = "") -> None:
    """Label, title, grid, legend; save as ``NAME{suffix}.png`` beside the report."""
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.set_title(textwrap.fill(exp.title, TITLE_WIDTH), fontsize=10)
    ax.grid(alpha=0.3, which="both")
    if ax.get_legend_handles_labels()[0]:
        ax.legend(fontsize=8)
    fig.tight_layout()
    save_figure(fig, out / f"{exp.name}{suffix}.png")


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
    fig, ax = subplots(figsize=(6.4, 4))
    means = {}
    for k, m in enumerate(methods):
        pts = [(v, *agg[(m, v)][:2]) for v in xs if (m, v) in agg]
        xv, mv, hv = (np.array(c, dtype=float) for c in zip(*pts, strict=True))
        means[m] = mv
        # side by side at each x, each its own marker: no point hides under another's
        ax.errorbar(dodge(xv, k, len(methods)), mv, yerr=np.nan_to_num(hv),
                    marker=MARKERS[k % len(MARKERS)], capsize=3, label=m)
    if len({len(v) for v in means.values()}) == 1:
        note_coinciding(ax, means, "s")
    ax.set_xticks(xs, [str(v) for v in xs])  # the grid's values, not 2.5 UAVs
    _finish(fig, ax, exp, out, AXIS_NAMES.get(x, x), "average AoI [s] (mean ± 95% CI)")
    table = [[m, v, *agg[(m, v)]] for m in methods for v in xs if (m, v) in agg]
    (out / f"{exp.name}.csv").write_text(_csv_text(["method", x, "avg_aoi_mean", "ci95",
                                                    "seeds"], table))
    pivot = [[v, *(_fmt(*agg[(m, v)][:2]) if (m, v) in agg else "–" for m in methods)]
             for v in xs]
    md = _md_table([x, *methods], pivot)
    return f"![{exp.name}]({exp.name}.png)\n\nAverage AoI [s], mean ± 95% CI:\n\n{md}"


def _learning_rows(r: CellResult) -> list[dict[str, str]] | None:
    path = r.run / "metrics.csv"
    if not path.is_file():
        return None
    return list(csv.DictReader(path.read_text().splitlines()))


def render_learning_curves(exp: Experiment, rows: list[CellResult], out: Path) -> str:
    """Training cost per episode, averaged over seeds and smoothed (paper Figs. 4 and 6)."""
    curves: dict[str, list[tuple[np.ndarray, np.ndarray]]] = defaultdict(list)
    for r in rows:
        data = _learning_rows(r)
        if not data:
            continue
        col = "avg_aoi" if "avg_aoi" in data[0] else "cost"
        # One row per update; its "episode" column counts the training episodes so far.
        episode = np.array([float(d.get("episode", i + 1)) for i, d in enumerate(data)])
        label = r.method + "".join(f", {k}={v}" for k, v in sorted(r.settings.items())
                                   if k in _varied(exp))
        curves[label].append((episode, np.array([float(d[col]) for d in data])))
    if not curves:
        return "No learner cell of this experiment wrote training metrics.\n"
    fig, ax = subplots(figsize=(6.4, 4))
    table = []
    for label, cs in curves.items():
        n = min(len(c) for _, c in cs)
        episode = cs[0][0][:n]
        mean = np.mean([c[:n] for _, c in cs], axis=0)
        smooth, w = centred_moving_average(mean)  # centred: no lag behind the curve
        h = w // 2
        ax.plot(episode[h:n - h], smooth, marker="o" if n < 30 else None, ms=3,
                label=f"{label} ({len(cs)} seeds" + (f", centred mean of {w} updates)"
                                                     if w > 1 else ")"))
        k = max(1, n // 10)
        table.append([label, int(episode[-1]), n, len(cs), f"{mean[:k].mean():.3f}",
                      f"{mean[-k:].mean():.3f}"])
    _finish(fig, ax, exp, out, "training episode", "average AoI of the episode [s]")
    header = ["run", "episodes", "updates", "seeds", "first_10pct_avg_aoi",
              "last_10pct_avg_aoi"]
    return f"![{exp.name}]({exp.name}.png)\n\n{_write_table(out, exp, header, table)}"


def _varied(exp: Experiment) -> set[str]:
    return {k for k, _ in exp.grid}


def cell_configs(r: CellResult):
    """The scenario of a heuristic or mfg cell's run, and its [heuristics] and [solver]
    configs."""
    from mfg.runs.config import load_with_sections
    from mfg.solver_config import SolverConfig
    from mfg.system.scenario import Scenario
    from rl.heuristics import HeuristicConfig

    return load_with_sections(Scenario, {"heuristics": HeuristicConfig, "solver": SolverConfig},
                              r.run / "config.toml")


def load_controller(r: CellResult):
    """The policy a cell trained or solved, and the scenario it acts in."""
    from mfg.solution_file import load_solution
    from rl.methods import METHODS, Kind, make_heuristic
    from rl.mfg_policy import MFGPolicy

    kind = METHODS[r.method].kind
    if kind is Kind.LEARNER:
        from rl.learned import load_policy

        return load_policy(r.run)
    scenario, parts = cell_configs(r)
    if kind is Kind.HEURISTIC:
        return make_heuristic(r.method, parts["heuristics"]), scenario
    return MFGPolicy(load_solution(r.solution)), scenario


def render_trajectories(exp: Experiment, rows: list[CellResult], out: Path) -> str:
    """One seeded episode per cell (first seed), every UAV's path over the sensors (Fig. 5)."""
    from mfg.system.layouts import scenario_sensors
    from rl.core import SwarmCore
    from rl.evaluate import episode_rngs, run_episodes

    if not rows:
        return "No finished cell.\n"
    first = min(x.seed for x in rows)
    cells = {(r.method, tuple(sorted(r.settings.items()))): r for r in rows if r.seed == first}
    methods = [m for m in exp.methods if any(k[0] == m for k in cells)]
    points = sorted({k[1] for k in cells})
    fig, axes = subplots(len(methods), len(points), squeeze=False,
                             figsize=(3.4 * len(points), 3.5 * len(methods)))
    for (row, m), (col, pt) in itertools.product(enumerate(methods), enumerate(points)):
        ax, r = axes[row, col], cells.get((m, pt))
        if r is None:
            ax.set_axis_off()
            continue
        policy, scenario = load_controller(r)
        core = SwarmCore(scenario, 1)
        track: list[np.ndarray] = []
        env_rng, pol_rng = episode_rngs(scenario.seed)
        # The core updates positions in place: keep copies.
        run_episodes(policy, core, env_rng, pol_rng,
                     lambda c, tr=track: tr.append(c.state.pos[0].copy()))
        path = np.stack(track)  # (T+1, I, 2)
        sensors = scenario_sensors(scenario)
        ax.scatter(sensors[:, 0], sensors[:, 1], s=6, c="k", marker="s", label="sensors")
        for i in range(path.shape[1]):
            ax.plot(path[:, i, 0], path[:, i, 1], lw=0.8,
                    label="UAV paths (one colour each)" if i == 0 else None)
        ax.scatter(path[0, :, 0], path[0, :, 1], s=14, facecolors="none", edgecolors="grey",
                   label="UAV starts", zorder=3)
        ax.scatter(path[-1, :, 0], path[-1, :, 1], s=14, c="grey", marker="x",
                   label="UAV ends", zorder=3)
        ax.set_xlim(0, scenario.area)
        ax.set_ylim(0, scenario.area)
        ax.set_aspect("equal")
        label_map_axes(ax)
        label = ", ".join(f"{k}={v}" for k, v in pt if k in _varied(exp))
        ax.set_title(f"{m}" + (f", {label}" if label else ""), fontsize=9)
    handles, labels = next((a.get_legend_handles_labels() for a in axes.ravel()
                            if a.get_legend_handles_labels()[0]), ([], []))
    # legend below the panels and the title wrapped to the figure's width (one column is
    # narrow): nothing cropped
    fig.legend(handles, labels, loc="lower center", ncol=min(len(labels), 2 * len(points)),
               fontsize=8)
    fig.suptitle(textwrap.fill(exp.title, int(11 * 3.4 * len(points))), fontsize=10)
    fig.tight_layout(rect=(0, 0.07 if len(points) == 1 else 0.04, 1, 1))
    save_figure(fig, out / f"{exp.name}.png")
    return (f"![{exp.name}]({exp.name}.png)\n\nOne seeded episode per panel: squares are"
            " sensors, circles the UAVs' starts, crosses their ends.\n")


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
    """Each method's simulated density against the PDE of the same scenario and seed."""
    from compare.density import empirical_density
    from compare.metrics import distances_over_time, sampling_floor

    sols = {(tuple(sorted(r.settings.items())), r.seed): r for r in rows if r.method == "mfg"}
    fig, ax = subplots(figsize=(6.4, 4))
    table = []
    curves: dict[str, np.ndarray] = {}
    for r in rows:
        ref = sols.get((tuple(sorted(r.settings.items())), r.seed))
        if ref is None:
            continue
        from mfg.solution_file import load_solution

        sol = load_solution(ref.solution)
        policy, scenario = load_controller(r)
        per_slot = (len(sol.t) - 1) // scenario.episode_slots
        pde = sol.m[::per_slot]
        episodes = 50
        sim, _ = empirical_density(policy, scenario, len(sol.x), episodes, scenario.seed)
        _, w1 = distances_over_time(sim, pde, scenario.area)
        _, floor = sampling_floor(pde, episodes * scenario.num_uavs, scenario.area,
                                  np.random.default_rng(scenario.seed))
        t = np.arange(len(w1)) * scenario.slot
        label = f"{r.method} (seed {r.seed})"
        curves[label] = w1
        k = len(curves) - 1
        ax.plot(t, w1, marker=MARKERS[k % len(MARKERS)], markevery=(k, max(1, len(t) // 8)),
                ms=4, ls=("-", "--", "-.", ":")[k % 4], label=label)
        table.append([r.method, r.seed, f"{w1.mean():.1f}", f"{w1.max():.1f}",
                      f"{floor.mean():.1f}"])
    if not table:
        return "No method has an mfg solution of the same scenario to compare with.\n"
    ax.plot(t, floor, "k--", label="sampling floor")
    note_coinciding(ax, curves, "m")  # e.g. two policies that both hover: one line hides
    _finish(fig, ax, exp, out, "time [s]", "W1 to the PDE density [m]")
    header = ["method", "seed", "w1_mean_m", "w1_max_m", "w1_sampling_floor_m"]
    return f"![{exp.name}]({exp.name}.png)\n\n{_write_table(out, exp, header, table)}"


def render_consistency(exp: Experiment, rows: list[CellResult], out: Path) -> str:
    """Swarms flying the solved v*: final-density error against the PDE per swarm size, and
    the average-AoI gap between simulator and PDE as the swarm grows at constant I x capacity."""
    from compare.consistency import density_error_vs_swarm_size, fitted_slope
    from mfg.solution_file import load_solution

    sizes = [10, 100, 1000, 10000]
    fig, ax = subplots(figsize=(5.5, 4))
    table = []
    for r in rows:
        if r.method != "mfg":
            continue
        _, scenario = load_controller(r)
        sol = load_solution(r.solution)
        res = density_error_vs_swarm_size(sol, scenario, sizes, agents_per_size=100_000,
                                          nbin=4, seed=r.seed)
        err = [x.rms_error for x in res]
        slope = fitted_slope(sizes, err)
        ax.loglog(sizes, err, "o-", label=f"seed {r.seed}: slope {slope:.2f}")
        table.append([r.seed, *(f"{e:.4f}" for e in err), f"{slope:.3f}"])
    if not table:
        return "No mfg cell.\n"
    ax.loglog(sizes, err[0] * (np.array(sizes) / sizes[0]) ** -0.5, "k--", label="I^(-1/2)")
    _finish(fig, ax, exp, out, "UAVs I", "RMS error of final 4x4 cell masses")
    header = ["seed", *(f"I={s}" for s in sizes), "slope"]
    density = f"![{exp.name}]({exp.name}.png)\n\n{_write_table(out, exp, header, table)}"
    return density + "\n" + render_aoi_gap(exp, rows, out)


def render_aoi_gap(exp: Experiment, rows: list[CellResult], out: Path) -> str:
    """Simulator against PDE average AoI for I = I_ref, 10 I_ref, 100 I_ref UAVs with polling
    capacity I_ref / I (:func:`compare.consistency.aoi_gap_vs_swarm_size`), each size run for
    the budget's ``eval_episodes`` episodes; written as ``NAME_aoi.png`` and ``NAME_aoi.csv``."""
    from compare.consistency import aoi_gap_vs_swarm_size
    from mfg.solution_file import load_solution

    fig, ax = subplots(figsize=(5.5, 4))
    table, skipped = [], []
    for r in rows:
        if r.method != "mfg":
            continue
        scenario, parts = cell_configs(r)
        if scenario.poll_capacity != 1.0:
            skipped.append(r.seed)  # the check scales the capacity from 1 at I_ref
            continue
        ref = scenario.num_uavs
        sizes = [i for i in (ref, 10 * ref, 100 * ref) if i <= 100_000]
        res = aoi_gap_vs_swarm_size(load_solution(r.solution), scenario, sizes,
                                    reference_uavs=ref, episodes=max(2, exp.budget.eval_episodes),
                                    temperature=parts["solver"].polling_temperature,
                                    seed=r.seed)
        xs = np.array([x.num_uavs for x in res], dtype=float)
        ax.errorbar(xs, [x.sim_aoi for x in res], yerr=np.nan_to_num([x.sim_ci95 for x in res]),
                    marker="o", capsize=3, label=f"simulator, seed {r.seed}")
        ax.plot(xs, [x.pde_aoi for x in res], "k--", label=f"PDE, seed {r.seed}")
        table += [[r.seed, x.num_uavs, f"{x.poll_capacity:.6g}", x.episodes, f"{x.sim_aoi:.4f}",
                   f"{x.sim_ci95:.4f}", f"{x.pde_aoi:.4f}", f"{x.gap:.4f}"] for x in res]
    if not table:
        return "No mfg cell with poll_capacity = 1 for the AoI check.\n"
    ax.set_xscale("log")
    _finish(fig, ax, exp, out, "UAVs I (polling capacity I_ref / I)", "average AoI [s]",
            suffix="_aoi")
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
