"""Experiments as data: a TOML file under ``experiments/`` names the methods, the settings common
to all runs, a grid of settings to vary, the seeds and a budget. It expands into *cells* — one
(method, settings, seed) each — and every cell is a short list of command lines that write its
results into one folder (:mod:`compare.engine.cell_runs`: each command a library call in the
worker's process). The sweep runner (``compare.engine``) executes cells; the report
(``compare.pages.report_cli``) reads their folders.

File format::

    title = "Fig. 3a: average AoI against the number of UAVs (J = 100)"
    name = "fig3a_uavs"               # optional; the file's stem by default
    figure = "aoi_vs"                 # how the report draws it (see FIGURES)
    x = "num_uavs"                    # the grid key on the x axis (aoi_vs)
    methods = ["rstd", "namas", "mfhppo"]
    seeds = [0, 1, 2]
    [set]                             # --set key=value for every cell (tables give dotted keys)
    num_sensors = 100
    [grid]                            # each key a list; the cells are their product
    num_uavs = [1, 10, 30]
    [budget]
    train_episodes = 3000             # learners only
    eval_episodes = 100

A cell's folder holds ``run/`` (a ``train-rl``-style results folder with ``summary.json``),
for the ``mfg`` method ``solution/`` (a ``solve-mfg`` folder), and for the figures that draw a
simulation (:data:`FIGURE_RECORDS`: trajectories, density, consistency) ``records/``, written by
the cell's last command (:mod:`compare.simulations`), which the page then only reads.
"""

from __future__ import annotations

import hashlib
import itertools
import re
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from mfg.runs.config import UserInputError, flatten, read_toml
from mfg.runs.results import check_name
from rl.methods import METHODS, SECTION_METHODS, SECTIONS, Learner
from rl.run_api import Budget

FIGURES = ("aoi_vs", "learning_curves", "trajectories", "density", "price_of_anarchy",
           "consistency")
# The record (compare.simulations) that each cell of a figure's experiment writes after its
# run, and which methods' cells write it: the renderers only read these records.
FIGURE_RECORDS: dict[str, tuple[str, tuple[str, ...] | None]] = {
    "trajectories": ("trajectory", None),  # None: every method
    "density": ("positions", None),
    "consistency": ("consistency", ("mfg",)),
}
CELL_PLACEHOLDER = "{cell}"
# The ``--set`` sections (``NAME.key``) and the methods whose commands read them come from the
# registry (rl.methods.SECTION_METHODS): a heuristic reads ``heuristics.*`` (train-rl --algo
# NAME), a PPO learner ``ppo.*``, MADQN ``madqn.*``, the MFG method ``solver.*`` (solve-mfg,
# then evaluate-mfg). Any other section in a cell would make its command fail (or, for a
# learner's ``heuristics.*``, be silently dropped), so :func:`check_settings` refuses it before
# any cell runs.


KEY_MAX = 200  # characters of a cell's folder name


@dataclass(frozen=True)
class Cell:
    """One run: a method, its settings (``key -> value`` for ``--set``) and a seed."""

    experiment: str
    method: str
    settings: tuple[tuple[str, Any], ...]
    seed: int
    record: str | None = None  # the page's simulation run after it (compare.simulations)

    @property
    def key(self) -> str:
        """A readable, filesystem-safe, unique name for the cell's folder. Names longer than
        KEY_MAX characters (big grids) keep their start and end a hash of the whole name, so
        that they stay unique and within the 255 bytes a file name may have."""
        parts = [self.method] + [f"{k}={fmt(v)}" for k, v in self.settings] + [
            f"seed={self.seed}"]
        name = re.sub(r"[^A-Za-z0-9_.=-]+", "-", "__".join(parts))
        if len(name) <= KEY_MAX:
            return name
        digest = hashlib.sha256(name.encode()).hexdigest()[:16]
        return f"{name[:KEY_MAX - 18]}__{digest}"

    def value(self, key: str, default: Any = None) -> Any:
        """The cell's setting ``key`` (``default`` when it does not set it)."""
        return dict(self.settings).get(key, default)


@dataclass(frozen=True)
class Experiment:
    name: str
    title: str
    figure: str
    methods: tuple[str, ...]
    seeds: tuple[int, ...]
    settings: tuple[tuple[str, Any], ...] = ()
    grid: tuple[tuple[str, tuple[Any, ...]], ...] = ()
    x: str | None = None
    budget: Budget = field(default_factory=Budget)

    def cells(self) -> list[Cell]:
        """Every (method, grid point, seed); grid values override the common settings."""
        keys = [k for k, _ in self.grid]
        out = []
        for method in self.methods:
            record = self.record_of(method)
            for point in itertools.product(*(vals for _, vals in self.grid)):
                merged = dict(self.settings) | dict(zip(keys, point, strict=True))
                for seed in self.seeds:
                    out.append(Cell(self.name, method, tuple(sorted(merged.items())), seed,
                                    record))
        return out

    def record_of(self, method: str) -> str | None:
        """The record a cell of ``method`` writes for this experiment's figure, if any."""
        record, methods = FIGURE_RECORDS.get(self.figure, (None, None))
        return record if methods is None or method in methods else None


def fmt(v: Any) -> str:
    """A setting's value as its command line writes it (``true``/``false`` for booleans)."""
    if isinstance(v, bool):
        return "true" if v else "false"
    return str(v)


def _need(data: Mapping[str, Any], key: str, kind: type, where: str) -> Any:
    if key not in data:
        raise UserInputError(f"{where}: missing key {key!r}")
    if not isinstance(data[key], kind):
        raise UserInputError(f"{where}: {key} must be a {kind.__name__}, got {data[key]!r}")
    return data[key]


def load_experiment(path: str | Path) -> Experiment:
    """Read and check one experiment file; errors name the file and the key."""
    p = Path(path)
    data = read_toml(p)
    where = str(p)
    known = {"name", "title", "figure", "x", "methods", "seeds", "set", "grid", "budget"}
    unknown = sorted(set(data) - known)
    if unknown:
        raise UserInputError(f"{where}: unknown key {unknown[0]!r}: known keys are"
                             f" {', '.join(sorted(known))}")
    figure = _need(data, "figure", str, where)
    if figure not in FIGURES:
        raise UserInputError(f"{where}: figure = {figure!r} is not allowed: expected one of"
                             f" {', '.join(FIGURES)}")
    methods = tuple(_need(data, "methods", list, where))
    bad = [m for m in methods if m not in METHODS]
    if bad or not methods:
        raise UserInputError(f"{where}: methods {bad or '[]'} not allowed: expected some of"
                             f" {', '.join(METHODS)}")
    if len(set(methods)) != len(methods):  # its cells would be planned twice
        twice = next(m for m in methods if methods.count(m) > 1)
        raise UserInputError(f"{where}: methods lists {twice!r} twice: name each method once")
    seeds = tuple(_need(data, "seeds", list, where))
    if not seeds or not all(isinstance(s, int) and s >= 0 for s in seeds):
        raise UserInputError(f"{where}: seeds must be a non-empty list of integers >= 0")
    grid = data.get("grid", {})
    for k, v in grid.items():
        if not isinstance(v, list) or not v:
            raise UserInputError(f"{where}: grid.{k} must be a non-empty list")
    budget = data.get("budget", {})
    unknown_b = sorted(set(budget) - {"train_episodes", "eval_episodes"})
    if unknown_b:
        raise UserInputError(f"{where}: unknown key budget.{unknown_b[0]}")
    for k, v in budget.items():
        lo = 2 if k == "eval_episodes" else 1  # a confidence interval needs two episodes
        if not isinstance(v, int) or v < lo:
            raise UserInputError(f"{where}: budget.{k} = {v!r} is out of range: allowed"
                                 f" [{lo}, inf]")
    x = data.get("x")
    if figure == "aoi_vs" and x not in grid:
        raise UserInputError(f"{where}: figure aoi_vs needs x = one of the grid keys")
    exp = Experiment(
        name=check_name(data.get("name", p.stem), where), title=_need(data, "title", str, where),
        figure=figure,
        methods=methods, seeds=seeds, settings=tuple(sorted(flatten(data.get("set", {})).items())),
        grid=tuple((k, tuple(v)) for k, v in grid.items()), x=x, budget=Budget(**budget),
    )
    check_settings(exp, where)
    return exp


def check_seeds(exp: Experiment, where: str) -> None:
    """Every seed must be one a scenario takes (its range), before any cell runs."""
    from mfg.runs.config import from_mapping
    from mfg.system.scenario import Scenario

    for seed in exp.seeds:
        try:
            from_mapping(Scenario, {"seed": seed})
        except UserInputError as exc:
            raise UserInputError(f"{where}: {exc}") from None


def check_settings(exp: Experiment, where: str) -> None:
    """Every grid point's settings and every seed must be valid before any cell runs
    (one-line error)."""
    from mfg.runs.config import load_with_sections
    from mfg.system.scenario import Scenario

    check_seeds(exp, where)
    check_sections(exp, where)
    for point in {c.settings for c in exp.cells()}:
        try:
            load_with_sections(Scenario, SECTIONS, None,
                               [f"{k}={fmt(v)}" for k, v in point])
        except UserInputError as exc:
            raise UserInputError(f"{where}: {exc}") from None


def check_sections(exp: Experiment, where: str) -> None:
    """Refuse a section key (``ppo.*``, ``madqn.*``, ``heuristics.*``, ``solver.*``) in a cell
    whose method does not read it, and a ``ppo.*`` switch that contradicts the PPO variant
    (``ppo.use_lstm = true`` for ``mfhppo-nolstm``): one line naming the file and the key,
    before any cell runs, instead of the cell failing when it runs."""
    origin = {k: "set" for k, _ in exp.settings} | {k: "grid" for k, _ in exp.grid}
    for cell in exp.cells():
        for key, value in cell.settings:
            section, dot, name = key.partition(".")
            if not dot or section not in SECTION_METHODS:
                continue
            users = SECTION_METHODS[section]
            if cell.method not in users:
                raise UserInputError(
                    f"{where}: {origin[key]} key {key!r} does not apply to method"
                    f" {cell.method!r} ({section}.* is read only by {', '.join(users)}):"
                    " drop the key, or put that method in an experiment file of its own")
            method = METHODS[cell.method]
            fixed = method.fixed if isinstance(method, Learner) else {}
            if name in fixed and fmt(value).lower() != fmt(fixed[name]).lower():
                raise UserInputError(
                    f"{where}: {origin[key]} key {key!r} = {value!r} contradicts method"
                    f" {cell.method!r} (which sets {name} = {fmt(fixed[name])})")


def dumps_experiment(exp: Experiment) -> str:
    """The experiment as a TOML file that :func:`load_experiment` reads back to ``exp``."""
    from mfg.runs.config import dumps_toml

    data: dict[str, Any] = {"name": exp.name, "title": exp.title, "figure": exp.figure,
                            "methods": list(exp.methods), "seeds": list(exp.seeds)}
    if exp.x is not None:
        data["x"] = exp.x
    data["set"] = dict(exp.settings)  # a dotted key is written quoted: one key, as flattened
    data["grid"] = {k: list(v) for k, v in exp.grid}
    data["budget"] = {"train_episodes": exp.budget.train_episodes,
                      "eval_episodes": exp.budget.eval_episodes}
    return dumps_toml(data)
