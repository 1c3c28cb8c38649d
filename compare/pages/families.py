"""What the figures over seeds draw, as data: the families of seeds folders that differ only
in the setting a figure varies (:class:`Family`), Fig. 3's panels (:class:`Sweep`) and points
(:class:`Point`), Fig. 4's curves (:class:`CurveLine`). The pages (:mod:`.seed_figures`) and
the plots (:mod:`.seed_plots`) both read them; neither imports the other's types back."""

from __future__ import annotations

from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from compare.pages.claims import Sample, convergence_episode
from compare.stats import Interval, iqm_interval
from rl.methods import VARIANTS, variant

SYMBOLS = {"num_uavs": "I", "num_sensors": "J"}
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


def settings_text(pairs: Sequence[tuple[str, Any]]) -> str:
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
        return settings_text(self.fixed)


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
# Fig. 3's points and Fig. 4's curves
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


def methods_of(items: Sequence[Any]) -> list[str]:
    """The methods of ``items`` (points or curve lines), in their first order."""
    return list(dict.fromkeys(i.method for i in items))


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
        """Each seed's :func:`compare.pages.claims.convergence_episode` (NaN: under 10
        iterations)."""
        return np.array([convergence_episode(c) for c in self.curves])


def curve_lines(fam: Family, found: Sequence[Sample]) -> list[CurveLine]:
    """Every learner with training curves in the family, by method then swarm size."""
    lines = [CurveLine(s.method, dict(s.scenario)["num_uavs"], s.episodes, s.curves)
             for s in fam.members(found) if s.episodes > 0 and s.curves]
    return sorted(lines, key=lambda c: (ORDER[c.method], c.num_uavs))


