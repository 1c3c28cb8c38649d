"""A multi-seed plan (``experiments/seeds/*.toml``): the methods (variants of
:data:`rl.methods.VARIANTS`), the training seeds, the evaluation seed, the scenario and the
budget; read and checked before any run starts (:func:`load_plan`), written back as the
``plan.toml`` of its results folder (:func:`dumps_plan`). The format is described in
:mod:`compare.seeds.cli`.
"""

from __future__ import annotations

import itertools
from collections.abc import Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

from mfg.runs.config import (
    UserInputError,
    dumps_toml,
    flatten,
    from_mapping,
    load_with_sections,
    read_toml,
)
from mfg.runs.results import check_name
from mfg.solver_config import SolverConfig
from mfg.system.scenario import Scenario
from rl.methods import LEARNERS, VARIANTS, Kind, Variant, learner, variant


# The plan
@dataclass(frozen=True)
class Plan:
    name: str
    title: str
    methods: tuple[str, ...]
    seeds: tuple[int, ...]
    eval_seed: int = 0
    settings: tuple[tuple[str, Any], ...] = ()
    train_episodes: int = 3000
    eval_episodes: int = 100
    per_method: tuple[tuple[str, int], ...] = ()
    per_method_seeds: tuple[tuple[str, int], ...] = ()
    evaluation: str = "common"  # one of EVALUATIONS
    grid: tuple[tuple[str, tuple[Any, ...]], ...] = ()  # setting -> values: one plan per point
    figures: tuple[str, ...] = ()  # of FIGURES: drawn into the folder after the runs

    def points(self) -> list[Plan]:
        """The plan at every point of its grid (itself when it has none): each point's values
        join its settings, its name and title say them (``uavs__num_uavs=5``), its runs go to
        the subfolder of that name."""
        if not self.grid:
            return [self]
        keys = [k for k, _ in self.grid]
        out = []
        for values in itertools.product(*(v for _, v in self.grid)):
            at = dict(zip(keys, values, strict=True))
            settings = tuple(sorted({**dict(self.settings), **at}.items()))
            out.append(replace(  # the figures are the whole grid's, drawn from its folder
                self, grid=(), figures=(), settings=settings,
                name="__".join([self.name, *(f"{k}={v}" for k, v in at.items())]),
                title=f"{self.title} ({', '.join(f'{k} = {v}' for k, v in at.items())})"))
        return out

    def eval_seed_of(self, seed: int) -> int:
        """The seed whose episodes run ``seed`` is scored on: ``eval_seed`` for every run
        (``evaluation = "common"``), or its own (``"per_seed"``, as a sweep's cells are; run k
        of every method still shares seed k's episodes, so the pairing over seeds holds)."""
        return self.eval_seed if self.evaluation == "common" else seed

    @property
    def eval_seeds(self) -> tuple[int, ...]:
        """Every seed whose evaluation episodes some run is scored on."""
        return (self.eval_seed,) if self.evaluation == "common" else self.seeds

    def seeds_for(self, method: str) -> tuple[int, ...]:
        """The first N of the plan's seeds where ``[budget.per_method_seeds]`` says N."""
        return self.seeds[:dict(self.per_method_seeds).get(method, len(self.seeds))]

    def episodes_for(self, method: str) -> int:
        """A method's training episodes (0 for one that does not learn)."""
        if not variant(method).trains:
            return 0
        return dict(self.per_method).get(method, self.train_episodes)

    def scenario(self, seed: int) -> Scenario:
        """The plan's scenario with this seed (layout and episodes)."""
        return from_mapping(Scenario, {**self.scenario_settings(), "seed": seed})

    def scenario_settings(self) -> dict[str, Any]:
        """The settings of the task itself (every key but a method's own: a learner's
        ``ppo.*``/``madqn.*``, the MFG controller's ``solver.*``)."""
        return {k: v for k, v in self.settings if k.split(".")[0] not in METHOD_SECTIONS}

    def solver_settings(self) -> dict[str, Any]:
        """The MFG controller's own settings (``solver.polling = "matching"``: the mean-field
        model it is solved and flown with), passed to its ``solve-mfg``."""
        return {k: v for k, v in self.settings if k.split(".")[0] == SOLVER_SECTION}

    def learner_settings(self, method: Variant, seed: int) -> dict[str, Any]:
        """The typed settings of one learner's run (by dotted key): the scenario's, the plan's
        keys of this learner's own table (``ppo.clip`` for the PPO learners; another learner's
        keys are not its), and the seed."""
        section = learner_section(method)
        own = {k: v for k, v in self.settings if k.split(".")[0] == section}
        return {**self.scenario_settings(), **own, "seed": seed}

    @property
    def task(self) -> str:
        """The task's name in marl-eval's file: the scenario's settings."""
        return "uav_aoi" + "".join(f"_{k}={v}" for k, v in self.settings)

    def scaled(self, train_episodes: int | None, eval_episodes: int | None,
               seeds: int | None, methods: Sequence[str] | None) -> Plan:
        """The plan with a smaller (or other) budget from the command line."""
        new = replace(self, train_episodes=train_episodes or self.train_episodes,
                      eval_episodes=eval_episodes or self.eval_episodes,
                      seeds=self.seeds[:seeds] if seeds else self.seeds,
                      methods=tuple(methods) if methods else self.methods)
        if train_episodes:  # one budget for every learner when it is given
            new = replace(new, per_method=())
        if seeds:
            new = replace(new, per_method_seeds=tuple((m, min(n, seeds))
                                                      for m, n in new.per_method_seeds))
        return new


# a plan's learner settings (``"ppo.clip" = 0.3``): the learners' tables, from their registry
LEARNER_SECTIONS = frozenset(learner(a).section for a in LEARNERS)
SOLVER_SECTION = "solver"  # solve-mfg's [solver] table (mfg.solver_config.SolverConfig)
METHOD_SECTIONS = LEARNER_SECTIONS | {SOLVER_SECTION}


def learner_section(method: Variant) -> str:
    """The config table of one of our learners (``ppo``, ``madqn``), as ``train-rl`` reads it."""
    return learner(method.algo).section


def _fail(where: str, msg: str) -> None:
    raise UserInputError(f"{where}: {msg}")


def _int_at_least(where: str, name: str, value: Any, lo: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value < lo:
        _fail(where, f"{name} = {value!r} is out of range: allowed integers [{lo}, inf]")
    return value


BUDGET_KEYS = ("train_episodes", "eval_episodes", "per_method", "per_method_seeds")
# a named budget may also run a subset of the methods, under its own title
NAMED_BUDGET_KEYS = (*BUDGET_KEYS, "methods", "title")
PLAN_KEYS = ("name", "title", "methods", "seeds", "eval_seed", "evaluation", "set", "grid",
             "figures", "budget", "budgets")
FIGURES = ("fig3a", "fig3b", "fig4")  # the pages of compare.pages.seed_figures a plan may ask for
# the evaluation protocol: every run on the episodes of eval_seed, or each on its own seed's
EVALUATIONS = ("common", "per_seed")


def is_plan_file(path: str | Path) -> bool:
    """Whether a readable TOML file is a seeds plan rather than a grid experiment file (every
    experiment file names its ``figure``; a plan has none), so that one runner takes both."""
    try:
        return "figure" not in read_toml(Path(path))
    except (UserInputError, OSError):
        return False  # the experiment file's own reader says what is wrong with it


def budget_names(path: str | Path) -> tuple[str, ...]:
    """The named budgets of a plan file (``[budgets.NAME]``), in file order."""
    budgets = read_toml(Path(path)).get("budgets", {})
    return tuple(budgets) if isinstance(budgets, dict) else ()


def with_budget(data: dict[str, Any], name: str | None, where: str) -> dict[str, Any]:
    """The plan's data with the named budget ``[budgets.NAME]`` applied: its keys replace those
    of ``[budget]`` (a ``per_method`` table as a whole), its ``methods`` (some of the plan's)
    and ``title`` those of the plan; ``name`` None keeps ``[budget]``."""
    budgets = data.get("budgets", {})
    if not isinstance(budgets, dict) or any(not isinstance(b, dict) for b in budgets.values()):
        _fail(where, "budgets must hold named budget tables ([budgets.NAME])")
    rest = {k: v for k, v in data.items() if k != "budgets"}
    if name is None:
        return rest
    if name not in budgets:
        known = ", ".join(budgets) or "none (it has [budget] only)"
        _fail(where, f"--budget {name!r} is not a budget of this plan: its named budgets are"
                     f" {known}")
    named = budgets[name]
    unknown = sorted(set(named) - set(NAMED_BUDGET_KEYS))
    if unknown:
        _fail(where, f"unknown key budgets.{name}.{unknown[0]}: known keys are"
                     f" {', '.join(NAMED_BUDGET_KEYS)}")
    methods = named.get("methods", data.get("methods"))
    if "methods" in named and (not isinstance(methods, list) or not methods or any(
            m not in (data.get("methods") or ()) for m in methods)):
        _fail(where, f"budgets.{name}.methods = {methods!r}: expected some of the plan's"
                     " methods")
    base = data.get("budget", {})
    budget = {**(base if isinstance(base, dict) else {}),
              **{k: v for k, v in named.items() if k in BUDGET_KEYS}}
    return {**rest, "title": named.get("title", data.get("title")), "methods": methods,
            "budget": budget}


def load_plan(path: str | Path, budget: str | None = None) -> Plan:
    """Read and check a plan file at its ``[budget]`` or at the named budget ``budget``
    (:func:`with_budget`; every named budget is checked either way); errors are one line
    naming the file, the key and the range."""
    p = Path(path)
    data = read_toml(p)
    unknown = sorted(set(data) - set(PLAN_KEYS))
    if unknown:
        _fail(str(p), f"unknown key {unknown[0]!r}: known keys are"
                      f" {', '.join(sorted(PLAN_KEYS))}")
    if budget is None:  # every named budget is refused now, not when it is first run
        with_budget(data, None, str(p))
        for name in data.get("budgets", {}):
            _plan_from(with_budget(data, name, str(p)), p, f"{p} [budgets.{name}]")
    where = str(p) if budget is None else f"{p} [budgets.{budget}]"
    return _plan_from(with_budget(data, budget, where), p, where)


def _plan_from(data: dict[str, Any], p: Path, where: str) -> Plan:
    """The plan of ``data`` (one budget applied), every value checked."""
    if "title" not in data:
        _fail(where, "title is missing: give the plan a title = \"...\" (its report's heading)")
    if not isinstance(data["title"], str):
        _fail(where, f"title = {data['title']!r} must be a string")
    methods = data.get("methods")
    if (not isinstance(methods, list) or not methods
            or any(not isinstance(m, str) or m not in VARIANTS for m in methods)):
        _fail(where, f"methods = {methods!r}: expected a non-empty list of {', '.join(VARIANTS)}")
    if len(set(methods)) != len(methods):  # each would be run and reported twice
        twice = next(m for m in methods if methods.count(m) > 1)
        _fail(where, f"methods lists {twice!r} twice: name each method once")
    seeds = data.get("seeds")
    if (not isinstance(seeds, list) or len(seeds) < 2
            or any(not isinstance(s, int) or isinstance(s, bool) for s in seeds)
            or len(set(seeds)) != len(seeds)):
        _fail(where, f"seeds = {seeds!r}: expected a list of at least 2 distinct integers >= 0")
    for s in seeds:
        _int_at_least(where, "seeds[]", s, 0)
    budget = data.get("budget", {})
    if not isinstance(budget, dict):
        _fail(where, "budget must be a table (train_episodes, eval_episodes, per_method,"
                     " per_method_seeds)")
    for table in ("per_method", "per_method_seeds"):
        if not isinstance(budget.get(table, {}), dict):
            _fail(where, f"budget.{table} must be a table of method = integer")
    unknown_b = sorted(set(budget) - {"train_episodes", "eval_episodes", "per_method",
                                      "per_method_seeds"})
    if unknown_b:
        _fail(where, f"unknown key budget.{unknown_b[0]}")
    per_method = budget.get("per_method", {})
    for m, n in per_method.items():
        if m not in VARIANTS:
            _fail(where, f"budget.per_method.{m}: not a method ({', '.join(VARIANTS)})")
        _int_at_least(where, f"budget.per_method.{m}", n, 1)
    per_method_seeds = budget.get("per_method_seeds", {})
    for m, n in per_method_seeds.items():
        if m not in VARIANTS:
            _fail(where, f"budget.per_method_seeds.{m}: not a method ({', '.join(VARIANTS)})")
        if _int_at_least(where, f"budget.per_method_seeds.{m}", n, 1) > len(seeds):
            _fail(where, f"budget.per_method_seeds.{m} = {n} is out of range: allowed [1,"
                         f" {len(seeds)}] (the plan's seeds)")
    settings = data.get("set", {})
    if not isinstance(settings, dict):
        _fail(where, "set must be a table of scenario (and ppo.* / madqn.* learner, solver.*"
                     " MFG) settings")
    settings = flatten(settings)  # "ppo.clip" = 0.3 and [set.ppo] clip = 0.3 are one key
    evaluation = data.get("evaluation", "common")
    if evaluation not in EVALUATIONS:
        _fail(where, f"evaluation = {evaluation!r} is not allowed: expected one of"
                     f" {', '.join(map(repr, EVALUATIONS))}")
    plan = Plan(
        name=check_name(data.get("name", p.stem), where), title=data["title"],
        methods=tuple(methods),
        seeds=tuple(seeds), eval_seed=_int_at_least(where, "eval_seed", data.get("eval_seed", 0),
                                                    0),
        settings=tuple(sorted(settings.items())),
        train_episodes=_int_at_least(where, "budget.train_episodes",
                                     budget.get("train_episodes", 3000), 1),
        eval_episodes=_int_at_least(where, "budget.eval_episodes",
                                    budget.get("eval_episodes", 100), 2),
        per_method=tuple(sorted(per_method.items())),
        per_method_seeds=tuple(sorted(per_method_seeds.items())), evaluation=evaluation,
        grid=_grid(data.get("grid", {}), settings, where),
        figures=_figures(data.get("figures", []), where))
    try:
        for point in plan.points():
            for seed in (point.eval_seed, *point.seeds):  # in range: refused before any run
                point.scenario(seed)
            _check_learner_settings(point)
    except UserInputError as exc:
        _fail(where, str(exc))
    return plan


def _figures(figures: Any, where: str) -> tuple[str, ...]:
    if (not isinstance(figures, list) or any(f not in FIGURES for f in figures)
            or len(set(figures)) != len(figures)):
        _fail(where, f"figures = {figures!r}: expected some of {', '.join(FIGURES)}, each once")
    return tuple(figures)


def _grid(grid: Any, settings: dict[str, Any], where: str
          ) -> tuple[tuple[str, tuple[Any, ...]], ...]:
    """``[grid]``: settings (``[set]`` keys) each with a non-empty list of distinct values, none
    also in ``[set]``."""
    if not isinstance(grid, dict):
        _fail(where, "grid must be a table of setting = [values]")
    out = []
    for key, values in flatten(grid).items():
        if (not isinstance(values, list) or not values
                or len({repr(v) for v in values}) != len(values)):
            _fail(where, f"grid.{key} = {values!r}: expected a non-empty list of distinct values")
        if key in settings:
            _fail(where, f"grid.{key} is also in [set]: give it in one of them")
        out.append((key, tuple(values)))
    return tuple(out)


def _check_learner_settings(plan: Plan) -> None:
    """Resolve every learner's config, and the MFG controller's solver config, once (cheap:
    nothing is built), so that a bad ``ppo.*`` or ``solver.*`` key or value is refused before
    any run starts."""
    # Imported here, not at the top: rl.train_run imports torch (seconds), which reading a
    # plan of heuristics, or a grid file through compare.spec, never needs.
    from rl.train_run import resolve_configs

    for name in plan.methods:
        method = variant(name)
        if method.kind is Kind.LEARNER:
            resolve_configs(method.algo, method.preset,
                            settings=plan.learner_settings(method, plan.eval_seed))
    if plan.solver_settings():
        load_with_sections(Scenario, {SOLVER_SECTION: SolverConfig},
                           settings=plan.solver_settings())


def method_section(method: Variant) -> str | None:
    """The ``[set]`` table a method reads its own keys from: a learner's, the MFG controller's
    ``solver``, or None (heuristics, BenchMARL)."""
    if method.kind is Kind.LEARNER:
        return learner_section(method)
    return SOLVER_SECTION if method.kind is Kind.MFG else None


def check_learner_keys_used(plan: Plan, where: str) -> None:
    """Refuse a ``ppo.*`` / ``madqn.*`` / ``solver.*`` key of a plan file that no method of the
    plan reads: it would change nothing. For the file the user gives only: the ``plan.toml`` of
    a ``--methods`` subset keeps the file's keys (its task's name)."""
    used = {method_section(variant(m)) for m in plan.methods}
    for key, _ in plan.settings:
        section = key.split(".")[0]
        if section in METHOD_SECTIONS and section not in used:
            reader = "the MFG controller" if section == SOLVER_SECTION else "its learners"
            _fail(where, f"set key {key!r} applies to no method of the plan ({section}.* is"
                         f" read by {reader} only): drop it")


def dumps_plan(plan: Plan) -> str:
    """The plan as a TOML file that :func:`load_plan` reads back."""
    data: dict[str, Any] = {"name": plan.name, "title": plan.title,
                            "methods": list(plan.methods), "seeds": list(plan.seeds),
                            "eval_seed": plan.eval_seed, "set": dict(plan.settings),
                            "budget": {"train_episodes": plan.train_episodes,
                                       "eval_episodes": plan.eval_episodes,
                                       "per_method": dict(plan.per_method),
                                       "per_method_seeds": dict(plan.per_method_seeds)}}
    if plan.evaluation != "common":  # the default is left out: older folders' bytes kept
        data["evaluation"] = plan.evaluation
    if plan.grid:
        data["grid"] = {k: list(v) for k, v in plan.grid}
    if plan.figures:
        data["figures"] = list(plan.figures)
    return dumps_toml(data)
