"""The paper's Fig. 3a, 3b and 4 over training seeds, drawn from ``mfaoi-compare seeds`` folders
(and sweep folders, whose cells at several scenarios join the families as one source each;
the command is :mod:`compare.seed_figures_cli`).

Fig. 3a is the average AoI against the number of UAVs I at J = 100, Fig. 3b against the number
of sensors J at I = 20, Fig. 4 the training curves (MF-HPPO at I = 30 against MADQN at I = 20
and I = 30, J = 100). A seeds folder is one scenario, so ``mfaoi-compare figures DIR ...``
groups the folders into families that differ only in the setting a figure varies (every other
setting equal, :func:`compare.claims.context` included: runs of another layout or clip are not
the same experiment). A point of Fig. 3 is the IQM of one method's per-seed mean AoI with its
stratified-bootstrap 95% CI (:func:`compare.stats.iqm_interval`); Fig. 4 draws every learner's
training curves over seeds across the folders of Fig. 3a's family, one line per (method, I).
A figure that the folders cannot draw (fewer than two x values) is skipped with a line that
says why; the folders are only read.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from compare.claims import Sample, convergence_episode
from compare.claims_cli import source_line
from compare.seed_plots import sweep_figure, training_figure
from compare.seed_table import Table, csv_text, environment_line, run_seconds
from compare.stats import Interval, iqm_interval
from mfg.plots import save_figure
from rl.methods import VARIANTS, variant

SYMBOLS = {"num_uavs": "I", "num_sensors": "J"}
FIG4 = "seeds_fig4_training"
ORDER = {m: k for k, m in enumerate(VARIANTS)}  # one method order in every figure and table


@dataclass(frozen=True)
class Sweep:
    """One panel of Fig. 3: the average AoI against ``key``, every other setting fixed (the
    family at ``prefer`` where the folders hold one)."""

    name: str  # the files' stem in --docs
    figure: str
    key: str
    axis: str
    prefer: tuple[str, Any]
    paper: str  # the values the paper's figure has
    log_x: bool  # I spans 1 to 30: a log axis spreads the small swarms


SWEEPS = (
    Sweep("seeds_fig3a_uavs", "Fig. 3a", "num_uavs", "number of UAVs", ("num_sensors", 100),
          "I = 1, 5, 10, 20, 30 at J = 100", True),
    Sweep("seeds_fig3b_sensors", "Fig. 3b", "num_sensors", "number of sensors",
          ("num_uavs", 20), "J = 100, 200, 300, 400 at I = 20", False),
)


def _settings(pairs: Sequence[tuple[str, Any]]) -> str:
    """``J = 100, layout = uniform``."""
    return ", ".join(f"{SYMBOLS.get(k, k)} = {v}" for k, v in pairs)


# --------------------------------------------------------------------------------------------
# Families of folders
@dataclass(frozen=True)
class Family:
    """Seeds folders that differ only in ``key``: one folder per value of it."""

    key: str
    fixed: tuple[tuple[str, Any], ...]  # the other scenario settings
    context: tuple[tuple[str, str], ...]  # every other setting of the runs
    sources: tuple[tuple[Any, str], ...]  # (value of key, folder), ascending
    dropped: tuple[str, ...] = ()  # folders at a value another folder (named first) holds

    @property
    def xs(self) -> list[Any]:
        """The values of ``key``, ascending."""
        return [x for x, _ in self.sources]

    def members(self, found: Sequence[Sample]) -> list[Sample]:
        """The family's samples, ascending in ``key``, without the methods that share another
        method's training (the same curves, scored otherwise). A sweep folder is one source
        at several scenarios: only those of the family count."""
        rank = {(x, src): k for k, (x, src) in enumerate(self.sources)}

        def at(s: Sample) -> tuple[Any, str]:
            return dict(s.scenario)[self.key], s.source

        return sorted((s for s in found if at(s) in rank and _group(s, self.key) == (
                       self.fixed, self.context) and not variant(s.method).sampled),
                      key=lambda s: (rank[at(s)], ORDER[s.method]))

    @property
    def where(self) -> str:
        """The other scenario settings: ``J = 100``."""
        return _settings(self.fixed)


def families(found: Sequence[Sample], key: str) -> list[Family]:
    """The folders grouped by everything but ``key`` (in the order first named); where two
    folders hold the same scenario, the first named is kept and the other listed as dropped."""
    groups: dict[tuple, dict[Any, str]] = {}
    dropped: dict[tuple, list[str]] = {}
    for s in found:
        group = _group(s, key)
        at = groups.setdefault(group, {})
        x = dict(s.scenario)[key]
        if at.setdefault(x, s.source) != s.source and s.source not in dropped.get(group, []):
            dropped.setdefault(group, []).append(s.source)
    return [Family(key, group[0], group[1], tuple(sorted(at.items())),
                   tuple(dropped.get(group, ()))) for group, at in groups.items()]


def _group(s: Sample, key: str) -> tuple[tuple, tuple]:
    """What a family shares: every scenario setting but ``key``, and every other setting."""
    return tuple((k, v) for k, v in s.scenario if k != key), s.context


def choose(found: Sequence[Sample], key: str, prefer: tuple[str, Any]) -> Family:
    """The family at ``prefer`` if there is one (else any), the one with the most values of
    ``key`` (the first named on a tie)."""
    fams = families(found, key)
    preferred = [f for f in fams if prefer in f.fixed] or fams
    return max(preferred, key=lambda f: len(f.sources))


# --------------------------------------------------------------------------------------------
# Fig. 3: the IQM against one setting
@dataclass(frozen=True)
class Point:
    """One method at one value of the swept setting."""

    method: str
    x: Any
    runs: int
    episodes: int
    iqm: Interval
    floor: float = float("nan")  # the relaxation floor of the point's evaluation episodes

    def cell(self) -> str:
        """The Markdown cell: ``IQM [lo, hi] (runs × episodes), IQM / floor``."""
        ratio = f", {self.iqm.value / self.floor:.2f}× floor" if self.floor > 0 else ""
        return f"{self.iqm.text(3)} ({self.runs} × {self.episodes}){ratio}"


def sweep_points(fam: Family, found: Sequence[Sample]) -> list[Point]:
    """IQM [95% CI] of every method at every value, leaving out a method run at one value only
    (a line needs two points)."""
    members = fam.members(found)
    at = Counter(s.method for s in members)
    pts = [Point(s.method, dict(s.scenario)[fam.key], len(s.scores), s.episodes,
                 iqm_interval(s.scores), s.floor) for s in members if at[s.method] >= 2]
    return sorted(pts, key=lambda p: (ORDER[p.method], p.x))


def _methods(items: Sequence[Any]) -> list[str]:
    return list(dict.fromkeys(i.method for i in items))


def plot_sweep(path: Path, sweep: Sweep, fam: Family, pts: Sequence[Point]) -> None:
    """Fig. 3a or 3b (:func:`compare.seed_plots.sweep_figure`) written to ``path``."""
    save_figure(sweep_figure(sweep, fam, pts), path)


def sweep_markdown(sweep: Sweep, fam: Family, pts: Sequence[Point], common: bool) -> str:
    """Method × value: ``IQM [lo, hi] (runs × episodes)``; ``common``: every folder evaluates
    its seeds on the same episodes."""
    symbol = SYMBOLS[fam.key]
    cells = {(p.method, p.x): p.cell() for p in pts}
    protocol = ("every seed of a folder evaluated on the same episodes" if common else
                "run k of a folder evaluated on seed k's episodes where its line above says so")
    lines = ["## Average AoI over seeds [s] (lower is better)", "",
             f"IQM of the per-seed mean AoI ({protocol}) with its stratified-bootstrap 95% CI"
             " (compare/stats.py), then (training seeds × training episodes; 0 episodes: a"
             " controller that does not learn) and the"
             " IQM as a ratio to the relaxation floor of the same episodes (every poll succeeds,"
             " I refreshes per slot, oldest first: no policy scores below it; rl/floor.py). A"
             f" method run at one {symbol} only is left out. The paper's {sweep.figure} has"
             f" {sweep.paper}.", "",
             "| method | " + " | ".join(f"{symbol} = {x}" for x in fam.xs) + " |",
             "|---|" + "---|" * len(fam.xs)]
    lines += [f"| {variant(m).label} (`{m}`) | "
              + " | ".join(cells.get((m, x), "—") for x in fam.xs) + " |" for m in _methods(pts)]
    floor = {p.x: p.floor for p in pts if p.floor > 0}
    if floor:
        lines.append("| relaxation floor | " + " | ".join(
            f"{floor[x]:.3f}" if x in floor else "—" for x in fam.xs) + " |")
    return "\n".join(lines) + "\n"


def sweep_csv(pts: Sequence[Point]) -> str:
    """One row per (method, value): method, x, runs, episodes, iqm, lo, hi."""
    return csv_text(("method", "x", "runs", "episodes", "iqm", "lo", "hi", "floor",
                     "iqm_over_floor"),
                    [(p.method, p.x, p.runs, p.episodes, p.iqm.value, p.iqm.low, p.iqm.high,
                      p.floor, p.iqm.value / p.floor) for p in pts])


# --------------------------------------------------------------------------------------------
# Fig. 4: training curves over seeds
@dataclass(frozen=True)
class CurveLine:
    """One learner's training curves at one swarm size, one per seed."""

    method: str
    num_uavs: int
    episodes: int
    curves: tuple[tuple[tuple[float, float], ...], ...]

    @property
    def label(self) -> str:
        """``MF-HPPO (default), I = 30``."""
        return f"{variant(self.method).label}, I = {self.num_uavs}"

    def ends(self) -> tuple[float, float]:
        """Median over seeds of the mean training AoI over the first and the last 10% of its
        iterations (at least one)."""
        def part(c: Sequence[tuple[float, float]], first: bool) -> float:
            k = max(1, len(c) // 10)
            return float(np.mean([a for _, a in (c[:k] if first else c[-k:])]))

        return (float(np.median([part(c, True) for c in self.curves])),
                float(np.median([part(c, False) for c in self.curves])))

    def convergence(self) -> np.ndarray:
        """Each seed's :func:`compare.claims.convergence_episode` (NaN: under 10 iterations)."""
        return np.array([convergence_episode(c) for c in self.curves])


def curve_lines(fam: Family, found: Sequence[Sample]) -> list[CurveLine]:
    """Every learner with training curves in the family, by method then swarm size."""
    lines = [CurveLine(s.method, dict(s.scenario)["num_uavs"], s.episodes, s.curves)
             for s in fam.members(found) if s.episodes > 0 and s.curves]
    return sorted(lines, key=lambda c: (ORDER[c.method], c.num_uavs))


def plot_training(path: Path, fam: Family, lines: Sequence[CurveLine]) -> None:
    """Fig. 4 (:func:`compare.seed_plots.training_figure`) written to ``path``."""
    save_figure(training_figure(fam, lines), path)


def _convergence_text(conv: np.ndarray) -> str:
    if not np.isfinite(conv).all():
        return "— (under 10 iterations)"
    return f"{np.median(conv):.0f} [{conv.min():.0f}, {conv.max():.0f}]"


def training_markdown(lines: Sequence[CurveLine]) -> str:
    """Each line's first- and last-10% training AoI and its convergence episode."""
    rows = ["## Training AoI over seeds [s]", "",
            "Median over seeds of each seed's mean training AoI over the first and the last 10%"
            " of its training iterations, and the convergence episode (the episode after which"
            " the 10-iteration moving average stays within 5% of the final level,"
            " compare/claims.py): median [min, max] over seeds. The paper's Fig. 4 shows MF-HPPO"
            " at I = 30 against MADQN at I = 20 and I = 30; here every learner of the folders"
            " at every I.", "",
            "| line | seeds | training episodes | first 10% | last 10% | convergence episode |",
            "|---|---|---|---|---|---|"]
    for c in lines:
        first, last = c.ends()
        rows.append(f"| {c.label} (`{c.method}`) | {len(c.curves)} | {c.episodes} |"
                    f" {first:.3f} | {last:.3f} | {_convergence_text(c.convergence())} |")
    return "\n".join(rows) + "\n"


def training_csv(lines: Sequence[CurveLine]) -> str:
    """The training table's numbers, one row per line (convergence empty under 10
    iterations)."""
    rows = []
    for c in lines:
        conv = c.convergence()
        ok = np.isfinite(conv).all()
        rows.append((c.method, c.num_uavs, len(c.curves), c.episodes, *c.ends(),
                     *((float(np.median(conv)), float(conv.min()), float(conv.max())) if ok
                       else ("", "", ""))))
    return csv_text(("method", "num_uavs", "runs", "episodes", "first10_median",
                     "last10_median", "convergence_median", "convergence_min",
                     "convergence_max"), rows)


# --------------------------------------------------------------------------------------------
# Pages
@dataclass(frozen=True)
class Page:
    """One figure's files: ``NAME.md``, ``NAME.png`` (drawn by ``draw``) and ``NAME.csv``."""

    name: str
    title: str
    fam: Family
    drawn: tuple[str, ...]  # the methods whose runs the figure shows
    body: str
    table: str
    draw: Callable[[Path], None]  # writes the PNG

    def text(self, command: str, tables: dict[str, Table], figure: bool,
             sweeps: Mapping[str, str] | None = None) -> str:
        """The page: title, what made it, the folders (seeds folders by ``tables``, sweep
        folders by their line in ``sweeps``), machine and time, figure, table."""
        sweeps = sweeps or {}
        sources = list(dict.fromkeys(src for _, src in self.fam.sources))
        used = [tables[src] for src in sources if src in tables]
        lines = [source_line(tables[src]) if src in tables else sweeps[src] for src in sources]
        kinds = "`mfaoi-compare seeds`" + (" and the sweeps" if len(used) < len(sources) else "")
        train_s = sum(run_seconds(t.out, m, r) for t in used for m in self.drawn
                      for r in t.results.get(m, {}).values())
        dropped = "".join(f"\n- `{d}`: left out, another folder named first holds its scenario"
                          for d in self.fam.dropped)
        image = f"![{self.title}]({self.name}.png)\n\n" if figure else ""
        return (f"# {self.title}\n\n"
                f"Made by `{command}` from the folders of {kinds} below, one"
                " scenario each (training episodes × training seeds per method; each folder's"
                " own page names the command that ran it). The paper trains for 3000"
                " episodes.\n\n" + "\n".join(lines) + dropped
                + "\n\nSettings the folders share:"
                f" {_settings(self.fam.fixed + self.fam.context)}.\n\n"
                f"Machine: {environment_line()}. Training took {train_s / 60:.1f} min of wall"
                " time in all, summed over the runs drawn.\n\n" + image + self.body)


def sweep_page(sweep: Sweep, found: Sequence[Sample]) -> Page | str:
    """Fig. 3a or 3b, or the line saying why it is not drawn."""
    fam = choose(found, sweep.key, sweep.prefer)
    symbol = SYMBOLS[sweep.key]
    if len(fam.xs) < 2:
        return (f"{sweep.figure} not drawn: it needs folders at two or more values of {symbol}"
                f" whose other settings are equal; the most the folders give is {symbol} ="
                f" {fam.xs[0]} ({fam.where})")
    pts = sweep_points(fam, found)
    if not pts:
        return (f"{sweep.figure} not drawn: no method was run at two or more of {symbol} ="
                f" {', '.join(map(str, fam.xs))} ({fam.where})")
    title = (f"{sweep.figure} over training seeds: average AoI against the {sweep.axis}"
             f" {symbol} ({fam.where})")
    common = all(s.evaluation == "common" for s in fam.members(found))
    return Page(sweep.name, title, fam, tuple(_methods(pts)),
                sweep_markdown(sweep, fam, pts, common), sweep_csv(pts),
                lambda path: plot_sweep(path, sweep, fam, pts))


def training_page(found: Sequence[Sample]) -> Page | str:
    """Fig. 4 across Fig. 3a's family (one folder is enough), or why it is not drawn."""
    fam = choose(found, "num_uavs", SWEEPS[0].prefer)
    lines = curve_lines(fam, found)
    if not lines:
        return f"Fig. 4 not drawn: no learner with training curves in the folders at {fam.where}"
    title = f"Fig. 4 over training seeds: training curves ({fam.where})"
    return Page(FIG4, title, fam, tuple(_methods(lines)), training_markdown(lines),
                training_csv(lines), lambda path: plot_training(path, fam, lines))
