"""The paper's claims, one registry, tested wherever the runs that test them exist.

A claim is a relative reduction of the average AoI, 1 − AoI(method) / AoI(baseline), made at
some scenarios (the abstract's at J = 100, Fig. 3b's at I = 20, J = 400), or a reduction of one
method's AoI between two swarm sizes (Fig. 3a: I = 1 to I = 30), or the convergence of
MF-HPPO's training. Ours is computed from :class:`Sample`\\ s (one method at one scenario: its
per-seed mean AoI, every seed evaluated on the same common-random-number episodes) as
1 − IQM(method) / IQM(baseline) with a stratified-bootstrap 95% CI over both methods' seeds,
and each claim gets a verdict (:func:`verdict`).

The samples come from ``mfaoi-compare seeds`` folders (:func:`compare.seeds.table.samples`,
one scenario per folder) or from ``mfaoi-compare report`` cells (:func:`samples_from_cells`),
and ``mfaoi-compare claims DIR ...`` (:mod:`compare.pages.claims_cli`) tests every claim over
several
seeds folders at once: the Fig. 3a drop needs a folder at I = 1 and one at I = 30.
"""

from __future__ import annotations

import csv
import io
import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from compare.stats import Interval, iqm_interval, reduction_interval
from mfg.system.scenario import Scenario
from rl.methods import LEARNERS

# The scenario settings a claim can be made at (resolved against the Scenario's defaults).
SCENARIO_KEYS = ("num_uavs", "num_sensors")
CONVERGENCE_EPISODES = 200  # "converges within 200 iterations" (read as training episodes)


@dataclass(frozen=True)
class Sample:
    """One method at one scenario: per-seed mean AoI (seconds, lower is better)."""

    source: str  # the seeds folder or the report experiment it came from
    scenario: tuple[tuple[str, Any], ...]  # (key, value) for SCENARIO_KEYS
    method: str
    scores: np.ndarray  # (runs,) per-seed mean AoI
    episodes: int  # training episodes (0: does not learn)
    curves: tuple[tuple[tuple[float, float], ...], ...] = ()  # per seed: (episode, AoI)
    context: tuple[tuple[str, str], ...] = ()  # every other setting (layout, clip, ...)
    floor: float = float("nan")  # the relaxation floor of its evaluation episodes (rl.floor)
    evaluation: str = "common"  # every seed on the same episodes, or "per_seed" (its own)

    def at(self, where: Mapping[str, Any]) -> bool:
        """Whether this sample's scenario has every setting of ``where``."""
        mine = dict(self.scenario)
        return all(mine.get(k) == v for k, v in where.items())

    @property
    def where(self) -> str:
        """``I = 20, J = 100``."""
        d = dict(self.scenario)
        return f"I = {d.get('num_uavs')}, J = {d.get('num_sensors')}"


@dataclass(frozen=True)
class Claim:
    """"``method``'s AoI is ``paper`` below ``baseline``'s" at the scenarios ``at`` selects;
    ``paper`` None: a row the paper lacks (our addition)."""

    text: str
    paper: float | None
    method: str
    baseline: str
    at: tuple[tuple[str, Any], ...] = ()
    up_to: bool = False  # "up to": a maximum over the scenarios; tested where ours is largest


@dataclass(frozen=True)
class SwarmDrop:
    """"``method``'s AoI drops by ``paper`` from I = ``start`` to I = ``end``" (Fig. 3a)."""

    text: str
    paper: float
    method: str
    start: int = 1
    end: int = 30
    at: tuple[tuple[str, Any], ...] = (("num_sensors", 100),)


_J100 = (("num_sensors", 100),)
_FIG3B = (("num_uavs", 20), ("num_sensors", 400))
CLAIMS: tuple[Claim, ...] = (
    Claim("MF-HPPO below MADQN (abstract: up to)", 0.45, "mfhppo", "madqn", _J100, True),
    Claim("MF-HPPO below random, RSTD (abstract: up to)", 0.57, "mfhppo", "rstd", _J100, True),
    Claim("MF-HPPO below RSTD (Fig. 3b)", 0.38, "mfhppo", "rstd", _FIG3B),
    Claim("MF-HPPO below NAMAS (Fig. 3b)", 0.33, "mfhppo", "namas", _FIG3B),
    Claim("MF-HPPO below MADQN (Fig. 3b)", 0.17, "mfhppo", "madqn", _FIG3B),
    Claim("MF-HPPO below NAMAS", None, "mfhppo", "namas", _J100),
    Claim("MF-HPPO below circular max-weight", None, "mfhppo", "circular"),
    Claim("MF-HPPO below greedy max-weight", None, "mfhppo", "greedy"),
    Claim("MF-HPPO below the MFG controller", None, "mfhppo", "mfg"),
    # the one-slot max-weight assignment (docs/model.md §4b), the strongest hand rule
    Claim("MF-HPPO below the matching heuristic", None, "mfhppo", "matching"),
    Claim("discrete variant: ours below BenchMARL MAPPO", None, "mfhppo-hover", "mappo"),
    Claim("discrete variant: ours below BenchMARL IPPO", None, "mfhppo-hover", "ippo"),
    Claim("discrete variant: ours below BenchMARL MAPPO, sampled", None, "mfhppo-hover",
          "mappo-sampled"),
    Claim("discrete variant: ours below BenchMARL IPPO, sampled", None, "mfhppo-hover",
          "ippo-sampled"),
    Claim("discrete variant: ours below greedy (hovering)", None, "mfhppo-hover",
          "greedy-hover"),
    # the peer at our learner's collections, epochs and gradient steps per episode (issue 22)
    Claim("discrete variant: ours below BenchMARL MAPPO at our batch", None, "mfhppo-hover",
          "mappo-matched"),
    Claim("discrete variant: ours below BenchMARL IPPO at our batch", None, "mfhppo-hover",
          "ippo-matched"),
    Claim("discrete variant: ours below BenchMARL MAPPO at our batch, sampled", None,
          "mfhppo-hover", "mappo-matched-sampled"),
    Claim("discrete variant: ours below BenchMARL IPPO at our batch, sampled", None,
          "mfhppo-hover", "ippo-matched-sampled"),
)
DROPS: tuple[SwarmDrop, ...] = (
    SwarmDrop("AoI drop from I = 1 to I = 30, MF-HPPO (Fig. 3a)", 0.61, "mfhppo"),
    SwarmDrop("AoI drop from I = 1 to I = 30, MADQN (Fig. 3a)", 0.37, "madqn"),
)


def context(settings: Mapping[str, Any]) -> tuple[tuple[str, str], ...]:
    """The settings of a run other than :data:`SCENARIO_KEYS` (with the layout resolved), which
    two samples must share to be compared."""
    rest = {k: str(v) for k, v in settings.items() if k not in SCENARIO_KEYS}
    rest.setdefault("layout", str(Scenario().layout))
    return tuple(sorted(rest.items()))


# --------------------------------------------------------------------------------------------
# Statistics and verdicts
def verdict(ci: Interval, paper: float | None, runs: int) -> str:
    """reproduced: the CI holds the paper's value; exceeded: the CI lies above it (the gap is
    larger than claimed); refuted: below it. Our rows: whether the gap is significant. A
    learner with one training seed has no CI over seeds, so no verdict."""
    if runs < 2:
        return "no CI (one training seed)"
    if paper is None:
        if ci.low > 0:
            return "lower AoI (significant)"
        return "higher AoI (significant)" if ci.high < 0 else "level (CI holds 0)"
    if ci.low <= paper <= ci.high:
        return "reproduced"
    return "exceeded" if ci.low > paper else "refuted"


def convergence_episode(curve: Sequence[Sequence[float]], tolerance: float = 0.05) -> float:
    """First training episode after which the (10-iteration moving average) training AoI stays
    within ``tolerance`` of its final level (the mean of the last 10% of iterations)."""
    if len(curve) < 10:
        return math.nan
    ep = np.array([c[0] for c in curve], dtype=float)
    aoi = np.array([c[1] for c in curve], dtype=float)
    smooth = np.convolve(aoi, np.ones(10) / 10, mode="valid")
    ep = ep[9:]
    final = aoi[-max(1, len(aoi) // 10):].mean()
    outside = np.nonzero(np.abs(smooth - final) > tolerance * final)[0]
    return float(ep[0] if len(outside) == 0 else ep[min(outside[-1] + 1, len(ep) - 1)])


# --------------------------------------------------------------------------------------------
# Rows
@dataclass(frozen=True)
class Row:
    """One tested claim."""

    claim: str
    where: str
    paper: float | None
    ours: Interval | None  # None: not testable with these samples
    runs: str  # "5 / 5"
    episodes: str  # "400 / 100"
    verdict: str
    source: str
    unit: str = "fraction"  # of paper and ours: "fraction" (a reduction) or "episodes"

    def cells(self) -> list[str]:
        """The Markdown table's cells."""
        episodes = self.unit == "episodes"
        paper = ("—" if self.paper is None else f"{self.paper:.0f} episodes" if episodes
                 else f"{100 * self.paper:.0f}%")
        if self.ours is None:
            ours = "not run"
        elif episodes:
            ours = f"IQM {self.ours.value:.0f} [{self.ours.low:.0f}, {self.ours.high:.0f}]"
        else:
            o = self.ours
            ours = f"{100 * o.value:.1f}% [{100 * o.low:.1f}, {100 * o.high:.1f}]"
        cells = [self.claim, self.where, paper, ours, self.runs, self.episodes, self.verdict,
                 self.source]
        return [c.replace("|", "\\|") for c in cells]  # a "|" would split a Markdown cell


def _pairs(samples: Sequence[Sample], method: str, baseline: str, where: Mapping[str, Any]
           ) -> list[tuple[Sample, Sample]]:
    """(method, baseline) samples from the same source, scenario and other settings, at a
    scenario ``where`` selects."""
    found = []
    for a in samples:
        if a.method != method or not a.at(where):
            continue
        for b in samples:
            if (b.method == baseline and b.source == a.source and b.scenario == a.scenario
                    and b.context == a.context):
                found.append((a, b))
    return found


def _learning_runs(a: Sample, b: Sample) -> int:
    """The fewest training seeds of the two, counting only a method that learns (a controller
    that does not learn differs between runs only by its own randomness)."""
    learners = [s for s in (a, b) if s.episodes > 0] or [a, b]
    return min(len(s.scores) for s in learners)


def claim_rows(samples: Sequence[Sample], untested: bool = True) -> list[Row]:
    """Every claim the samples can test (one row per scenario and source it is tested at);
    with ``untested``, a ``not run`` row for each of the paper's claims they cannot test."""
    rows: list[Row] = []
    for c in CLAIMS:
        pairs = _pairs(samples, c.method, c.baseline, dict(c.at))
        found = []
        for a, b in pairs:
            ci = reduction_interval(a.scores, b.scores)
            found.append(Row(f"{c.text} (`{c.method}` vs `{c.baseline}`)", a.where, c.paper, ci,
                             f"{len(a.scores)} / {len(b.scores)}",
                             f"{a.episodes} / {b.episodes}",
                             verdict(ci, c.paper, _learning_runs(a, b)), a.source))
        if c.up_to and len(found) > 1:  # the claim is about the largest; the rest are context
            top = max(found, key=lambda r: r.ours.value)
            found = [r if r is top else replace(r, verdict="below the largest (the claim is"
                                                " \"up to\")") for r in found]
        rows += found
        if not pairs and untested and c.paper is not None:
            rows.append(_untested(c.text, c.at, c.paper))
    for d in DROPS:
        rows += _drop_rows(samples, d, untested)
    rows += _convergence_rows(samples)
    return rows


def _untested(text: str, at: Iterable[tuple[str, Any]], paper: float) -> Row:
    symbols = {"num_uavs": "I", "num_sensors": "J"}
    where = ", ".join(f"{symbols.get(k, k)} = {v}" for k, v in at) or "any"
    return Row(text, where, paper, None, "", "", "not testable: no runs of both methods at this"
               " scenario", "")


def _drop_rows(samples: Sequence[Sample], d: SwarmDrop, untested: bool) -> list[Row]:
    """1 − IQM(AoI at I = end) / IQM(AoI at I = start), over the two scenarios' seeds."""
    at = dict(d.at)
    starts = [s for s in samples if s.method == d.method and s.at({**at, "num_uavs": d.start})]
    ends = [s for s in samples if s.method == d.method and s.at({**at, "num_uavs": d.end})]
    rows = []
    for a in ends:
        for b in starts:
            if a.context != b.context:  # another layout or setting: not the same experiment
                continue
            ci = reduction_interval(a.scores, b.scores)
            rows.append(Row(f"{d.text} (`{d.method}`)", f"I = {d.start} → {d.end}, J ="
                            f" {at.get('num_sensors')}", d.paper, ci,
                            f"{len(a.scores)} / {len(b.scores)}",
                            f"{a.episodes} / {b.episodes}",
                            verdict(ci, d.paper, _learning_runs(a, b)),
                            a.source if a.source == b.source else f"{b.source} → {a.source}"))
    if not rows and untested:
        rows.append(_untested(d.text, (("num_uavs", f"{d.start} and {d.end}"), *d.at), d.paper))
    return rows


def _convergence_rows(samples: Sequence[Sample]) -> list[Row]:
    """MF-HPPO's episode of convergence (IQM over seeds) against the paper's 200."""
    rows = []
    for s in samples:
        if s.method != "mfhppo" or not s.curves:
            continue
        conv = np.array([convergence_episode(c) for c in s.curves])
        if not np.isfinite(conv).all():  # said, not skipped: a short run cannot show it
            ci, holds = None, "not testable (a seed's curve has under 10 iterations)"
        else:
            ci = iqm_interval(conv)
            holds = ("reproduced" if ci.high <= CONVERGENCE_EPISODES else
                     "refuted" if ci.low > CONVERGENCE_EPISODES else "undecided (CI holds 200)")
            if len(conv) < 2:
                holds = "no CI (one training seed)"
        rows.append(Row(f"MF-HPPO converges within {CONVERGENCE_EPISODES} iterations (Fig. 4;"
                        " read as training episodes: the episode after which the training AoI"
                        f" stays within 5% of its final level, in a {s.episodes}-episode run)",
                        s.where, CONVERGENCE_EPISODES, ci, str(len(conv)), str(s.episodes), holds,
                        s.source, unit="episodes"))
    return rows


# --------------------------------------------------------------------------------------------
# Pages
HEADER = ("claim", "scenario", "paper", "ours [95% CI]", "seeds", "training episodes",
          "verdict", "runs")
EXPLAIN = ("Each claim is a relative reduction 1 − IQM(method) / IQM(baseline) of the"
           " per-seed mean AoI, with a stratified-bootstrap 95% CI over both methods' seeds"
           " (seeds and training episodes: method / baseline). Verdict: *reproduced* when the CI"
           " holds the paper's value, *exceeded* when it lies above it (a larger gap than"
           " claimed), *refuted* when it lies below; for the rows the paper lacks, whether the"
           " CI excludes 0. A verdict between methods trained for different budgets compares"
           " budgets as well as methods, and none is given for a learner with one seed.")


def claims_markdown(rows: Sequence[Row], heading: str = "## The paper's claims over seeds",
                    sources: bool = True) -> str:
    """The claims table (``sources``: with the column naming the runs each row comes from)."""
    keep = len(HEADER) if sources else len(HEADER) - 1
    lines = [heading, "", EXPLAIN, "", "| " + " | ".join(HEADER[:keep]) + " |",
             "|" + "---|" * keep]
    lines += ["| " + " | ".join(r.cells()[:keep]) + " |" for r in rows]
    return "\n".join(lines) + "\n"


def claims_csv(rows: Sequence[Row]) -> str:
    """The rows as CSV (reductions as fractions, convergence in episodes, as ``unit`` says;
    empty where not tested)."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(("claim", "scenario", "paper", "unit", "ours", "low", "high", "seeds",
                "training_episodes", "verdict", "source"))
    for r in rows:
        o = r.ours
        w.writerow((r.claim, r.where, "" if r.paper is None else r.paper, r.unit,
                    *(("", "", "") if o is None else (f"{o.value:.6g}", f"{o.low:.6g}",
                                                      f"{o.high:.6g}")),
                    r.runs, r.episodes, r.verdict, r.source))
    return buf.getvalue()


def samples_from_cells(results: Mapping[str, tuple[object, list[Any]]]) -> list[Sample]:
    """Samples from ``mfaoi-compare report`` cells (:class:`compare.pages.figures.CellResult`), one
    per experiment, scenario and method (settings the cells do not set take the Scenario's
    defaults; cells of other settings, e.g. a clip value, are kept apart by the source)."""
    default = Scenario()
    groups: dict[tuple, list[Any]] = {}
    for name, (exp, cells) in results.items():
        episodes = getattr(getattr(exp, "budget", None), "train_episodes", 0)
        for r in cells:
            scen = tuple((k, r.settings.get(k, getattr(default, k))) for k in SCENARIO_KEYS)
            groups.setdefault((name, context(r.settings), scen, r.method, episodes),
                              []).append(r)
    out = []
    for (name, other, scen, method, episodes), cells in groups.items():
        extra = ", ".join(f"{k}={v}" for k, v in other)
        out.append(Sample(f"{name} ({extra})", scen, method,
                          np.array([c.summary["avg_aoi_mean"] for c in cells], dtype=float),
                          episodes if method in LEARNERS else 0, context=other,
                          evaluation="per_seed"))  # a sweep cell: its own seed's episodes
    return out
