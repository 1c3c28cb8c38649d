"""The one reader of experiment files: :func:`load_spec` reads any experiment TOML, tells a grid
experiment file (``experiments/*.toml``: it names its ``figure``) from a seeds plan
(``experiments/seeds/*.toml``: ``methods`` and no ``figure``) by its keys, checks it with that
form's own reader (:func:`compare.experiments.load_experiment`,
:func:`compare.seeds.plan.load_plan`) and returns one typed :class:`Spec`: the methods as
variants, the seeds, the evaluation protocol, the settings, the grid, the named budgets and the
figures. ``mfaoi-sweep`` (grid files and plans alike), ``mfaoi-compare report`` and
``mfaoi-compare seeds`` open their files through it; ``claims`` and ``figures`` take results
folders, whose kept files :mod:`compare.records` and :mod:`compare.seeds.table` read.

The two forms differ in what their engines do with a spec: a grid file's cells each train and
are evaluated on their own seed's episodes (``per_seed``; :mod:`compare.engine`), a plan's runs
on the episodes of its ``eval_seed`` by default (``common``; :mod:`compare.seeds.cli`).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

from compare.experiments import Experiment, load_experiment
from compare.seeds.plan import Plan, load_plan
from mfg.runs.config import UserInputError, read_toml
from rl.methods import Variant, variant

GRID: Literal["grid"] = "grid"
SEEDS: Literal["seeds"] = "seeds"
Form = Literal["grid", "seeds"]
GRID_KEY = "figure"  # a grid experiment file names the figure its report draws
PLAN_KEY = "methods"  # a seeds plan names its methods and no figure
PER_SEED = "per_seed"  # the grid files' evaluation protocol (the plans' is their own)


@dataclass(frozen=True)
class Spec:
    """An experiment file of either form, read and checked: what both engines share, and the
    form's own object (``experiment`` for a grid file, ``plan`` for a seeds plan)."""

    path: Path
    form: Form
    name: str
    title: str
    methods: tuple[Variant, ...]
    seeds: tuple[int, ...]
    evaluation: str  # "per_seed" or "common" (compare.seeds.plan.EVALUATIONS)
    settings: tuple[tuple[str, Any], ...]
    grid: tuple[tuple[str, tuple[Any, ...]], ...]
    budgets: tuple[str, ...]  # the named budgets ([budgets.NAME]); a grid file has none
    figures: tuple[str, ...]
    experiment: Experiment | None = None
    plan: Plan | None = None

    def grid_file(self, command: str) -> Experiment:
        """The grid experiment this spec is, or a one-line refusal naming ``command``."""
        if self.experiment is None:
            raise UserInputError(f"{self.path}: {command} takes a grid experiment file (with"
                                 f" {GRID_KEY!r}); this is a seeds plan: run mfaoi-compare"
                                 f" seeds {self.path} (or mfaoi-sweep {self.path})")
        return self.experiment

    def seeds_plan(self, command: str) -> Plan:
        """The seeds plan this spec is, or a one-line refusal naming ``command``."""
        if self.plan is None:
            raise UserInputError(f"{self.path}: {command} takes a seeds plan (without"
                                 f" {GRID_KEY!r}); this is a grid experiment file: run"
                                 f" mfaoi-sweep {self.path} (or mfaoi-compare report)")
        return self.plan


def form_of(path: str | Path) -> Form:
    """Which form the file is, by its keys; one line naming the deciding keys otherwise."""
    data = read_toml(Path(path))
    if GRID_KEY in data:
        return GRID
    if PLAN_KEY in data:
        return SEEDS
    raise UserInputError(f"{path}: neither a grid experiment file (it has a {GRID_KEY!r} key)"
                         f" nor a seeds plan (it has {PLAN_KEY!r} and no {GRID_KEY!r}): it has"
                         f" keys {', '.join(sorted(data)) or 'none'}")


def load_spec(path: str | Path, budget: str | None = None) -> Spec:
    """Read and check any experiment file (a seeds plan at its named budget ``budget``, if
    given); errors are one line naming the file and the key."""
    p = Path(path)
    if form_of(p) == GRID:
        if budget is not None:
            raise UserInputError(f"--budget {budget!r}: {p} is a grid experiment file, which has"
                                 " no named budgets (override it with --train-episodes and"
                                 " --eval-episodes)")
        return _from_experiment(p, load_experiment(p))
    return _from_plan(p, load_plan(p, budget), tuple(read_toml(p).get("budgets", {})))


def _from_experiment(path: Path, exp: Experiment) -> Spec:
    return Spec(path, GRID, exp.name, exp.title, tuple(variant(m) for m in exp.methods),
                exp.seeds, PER_SEED, exp.settings, exp.grid, (), (exp.figure,), experiment=exp)


def _from_plan(path: Path, plan: Plan, budgets: tuple[str, ...]) -> Spec:
    return Spec(path, SEEDS, plan.name, plan.title, tuple(variant(m) for m in plan.methods),
                plan.seeds, plan.evaluation, plan.settings, plan.grid, budgets, plan.figures,
                plan=plan)
