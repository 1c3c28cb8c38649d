"""The paper's Fig. 3a, 3b and 4 over training seeds, drawn from ``mfaoi-compare seeds`` folders
(and sweep folders, whose cells at several scenarios join the families as one source each;
the command is :mod:`compare.pages.figures_cli`).

Fig. 3a is the average AoI against the number of UAVs I at J = 100, Fig. 3b against the number
of sensors J at I = 20, Fig. 4 the training curves (MF-HPPO at I = 30 against MADQN at I = 20
and I = 30, J = 100). A seeds folder is one scenario, so ``mfaoi-compare figures DIR ...``
groups the folders into families that differ only in the setting a figure varies (every other
setting equal, :func:`compare.pages.claims.context` included: runs of another layout or clip are not
the same experiment). A point of Fig. 3 is the IQM of one method's per-seed mean AoI with its
stratified-bootstrap 95% CI (:func:`compare.stats.iqm_interval`); Fig. 4 draws every learner's
training curves over seeds across the folders of Fig. 3a's family, one line per (method, I).
A figure that the folders cannot draw (fewer than two x values) is skipped with a line that
says why; the folders are only read.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from compare.pages.claims import Sample
from compare.pages.claims_cli import source_line
from compare.pages.families import (
    SYMBOLS,
    CurveLine,
    Family,
    Point,
    Sweep,
    choose,
    curve_lines,
    methods_of,
    settings_text,
    sweep_points,
)
from compare.pages.seed_plots import sweep_figure, training_figure
from compare.seeds.table import Table, csv_text, environment_line, run_seconds
from mfg.plots import save_figure
from rl.methods import variant

FIG4 = "seeds_fig4_training"


SWEEPS = (
    Sweep("seeds_fig3a_uavs", "Fig. 3a", "num_uavs", "number of UAVs", ("num_sensors", 100),
          "I = 1, 5, 10, 20, 30 at J = 100", True),
    Sweep("seeds_fig3b_sensors", "Fig. 3b", "num_sensors", "number of sensors",
          ("num_uavs", 20), "J = 100, 200, 300, 400 at I = 20", False),
)


# --------------------------------------------------------------------------------------------
# Fig. 3: the IQM against one setting
def plot_sweep(path: Path, sweep: Sweep, fam: Family, pts: Sequence[Point]) -> None:
    """Fig. 3a or 3b (:func:`compare.pages.seed_plots.sweep_figure`) written to ``path``."""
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
              + " | ".join(cells.get((m, x), "—") for x in fam.xs) + " |" for m in methods_of(pts)]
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
def plot_training(path: Path, fam: Family, lines: Sequence[CurveLine]) -> None:
    """Fig. 4 (:func:`compare.pages.seed_plots.training_figure`) written to ``path``."""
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
            " compare/pages/claims.py): median [min, max] over seeds. The paper's Fig. 4 shows"
            " MF-HPPO"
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
                f" {settings_text(self.fam.fixed + self.fam.context)}.\n\n"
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
    return Page(sweep.name, title, fam, tuple(methods_of(pts)),
                sweep_markdown(sweep, fam, pts, common), sweep_csv(pts),
                lambda path: plot_sweep(path, sweep, fam, pts))


def training_page(found: Sequence[Sample]) -> Page | str:
    """Fig. 4 across Fig. 3a's family (one folder is enough), or why it is not drawn."""
    fam = choose(found, "num_uavs", SWEEPS[0].prefer)
    lines = curve_lines(fam, found)
    if not lines:
        return f"Fig. 4 not drawn: no learner with training curves in the folders at {fam.where}"
    title = f"Fig. 4 over training seeds: training curves ({fam.where})"
    return Page(FIG4, title, fam, tuple(methods_of(lines)), training_markdown(lines),
                training_csv(lines), lambda path: plot_training(path, fam, lines))
