"""Multi-seed comparisons: every method trained (where it learns) with several seeds, every run
evaluated on the *same* common-random-number episodes, and the statistics over seeds.

A plan file (``experiments/seeds/*.toml``) names the methods, the training seeds, the scenario
and the budget::

    title = "Paper scale (I = 20, J = 100), over seeds"
    methods = ["rstd", "greedy", "mfhppo", "madqn"]
    seeds = [0, 1, 2, 3, 4]
    eval_seed = 0                 # the evaluation episodes and the sensor layout they use
    [set]                         # scenario settings (train-rl --set keys)
    num_uavs = 20
    [budget]
    train_episodes = 3000         # learners, unless [budget.per_method] says otherwise
    eval_episodes = 100
    [budget.per_method]
    madqn = 1000

Run ``k`` of a method trains on the scenario with ``seed = k`` (its training episodes, initial
weights *and* sensor layout), then is evaluated on the episodes of ``eval_seed`` (environment
stream of that seed: the same starts, ages, noise and poll outcomes for every method and run)
with the policy's own randomness from seed ``k``; a controller that does not learn differs
between runs only by that randomness (none for the deterministic ones). Methods are one
registry, :data:`METHODS`.

Layout of ``--out DIR``: ``plan.toml`` (as read), ``cells/METHOD__episodes=N__seed=K/`` (one
finished run: provenance, ``metrics.csv`` and ``checkpoint.pt`` for learners, ``result.json``
last), ``mfg_solution/`` (the MFG controller's solution), and the aggregate: ``seeds.csv`` (per
run), ``iqm.csv``, ``improvement.csv``, ``paired.csv``, ``marl_eval.json``, ``curves.csv``,
``training_curves.png`` and ``report.md``. A run trains in
``cells/.METHOD__episodes=N__seed=K.training/`` (checkpointed every ``checkpoint_every``
episodes and on Ctrl-C) and is renamed into place when its evaluation is written, so rerunning
the same command resumes: finished runs are kept, an interrupted learner continues from its
checkpoint.
"""

from __future__ import annotations

import csv
import io
import json
import math
import os
import platform
import subprocess
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path
from typing import Any

import numpy as np
import torch

from compare.claims import SCENARIO_KEYS, Sample, claim_rows, claims_markdown, context
from compare.marl_eval import write_marl_eval
from compare.stats import (
    iqm_interval,
    mean_interval,
    probability_of_improvement,
)
from compare.sweep.backends import BACKENDS  # the same two as mfaoi-sweep's
from mfg.runs.commandline import DOCS_DIR, WORKERS, add_renamed_option
from mfg.runs.config import UserInputError, dumps_toml, flatten, from_mapping, read_toml
from mfg.runs.parent import child_env
from mfg.runs.results import (
    check_name,
    install_folder,
    out_lock,
    read_json,
    remove_results_folder,
    write_json,
    write_provenance,
    write_text,
)
from mfg.system.scenario import Scenario
from rl.evaluate import episode_rngs, mean_ci95, run_episodes
from rl.floor import relaxation_floor
from rl.memory import check_evaluation_memory
from rl.methods import LEARNERS, learner

CELLS = "cells"
MAX_WORKERS = 1024
RESULT = "result.json"
CHECKPOINT_EVERY = 100


# --------------------------------------------------------------------------------------------
# The methods: one registry
@dataclass(frozen=True)
class Method:
    """How a method makes a policy. ``kind``: heuristic (no training), learner (ours, trained
    with ``train-rl``'s trainer), mfg (the mean-field equilibrium's controller), benchmarl (a
    BenchMARL algorithm on the discrete variant). ``discrete``: sensor choice only, motion by
    the hovering rule (rl.discrete_task)."""

    kind: str
    algo: str
    preset: str = "default"
    discrete: bool = False
    label: str = ""
    sampled: bool = False  # benchmarl: score a sample of the actor, not its mode


METHODS: dict[str, Method] = {
    "rstd": Method("heuristic", "rstd", label="RSTD (random)"),
    "namas": Method("heuristic", "namas", label="NAMAS"),
    "circular": Method("heuristic", "circular", label="circular max-weight"),
    "greedy": Method("heuristic", "greedy", label="greedy max-weight"),
    "matching": Method("heuristic", "matching", label="max-weight assignment"),
    "mfg": Method("mfg", "mfg", label="MFG controller"),
    "mfhppo": Method("learner", "mfhppo", label="MF-HPPO (default)"),
    "mfhppo-announce": Method("learner", "mfhppo", preset="announce",
                              label="MF-HPPO (announce, 4 rounds)"),
    "madqn": Method("learner", "madqn", label="MADQN"),
    "mfhppo-nolstm": Method("learner", "mfhppo-nolstm", label="MF-HPPO without LSTM"),
    # the discrete variant: sensor choice only, every UAV hovers
    "rstd-hover": Method("heuristic", "rstd", discrete=True, label="random sensor, hovering"),
    "greedy-hover": Method("heuristic", "greedy", discrete=True, label="greedy, hovering"),
    "mfhppo-hover": Method("learner", "mfhppo", discrete=True,
                           label="MF-HPPO on the discrete variant"),
    "mappo": Method("benchmarl", "mappo", discrete=True, label="BenchMARL MAPPO (defaults)"),
    "ippo": Method("benchmarl", "ippo", discrete=True, label="BenchMARL IPPO (defaults)"),
    # the same trained actors (read back, not retrained) scored by a sample instead of the
    # mode that BenchMARL's evaluation uses by default
    "mappo-sampled": Method("benchmarl", "mappo", discrete=True, sampled=True,
                            label="BenchMARL MAPPO, sampled"),
    "ippo-sampled": Method("benchmarl", "ippo", discrete=True, sampled=True,
                           label="BenchMARL IPPO, sampled"),
}


# --------------------------------------------------------------------------------------------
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

    def seeds_for(self, method: str) -> tuple[int, ...]:
        """The first N of the plan's seeds where ``[budget.per_method_seeds]`` says N."""
        return self.seeds[:dict(self.per_method_seeds).get(method, len(self.seeds))]

    def episodes_for(self, method: str) -> int:
        """A method's training episodes (0 for one that does not learn)."""
        if METHODS[method].kind in ("heuristic", "mfg"):
            return 0
        return dict(self.per_method).get(method, self.train_episodes)

    def scenario(self, seed: int) -> Scenario:
        """The plan's scenario with this seed (layout and episodes)."""
        return from_mapping(Scenario, {**self.scenario_settings(), "seed": seed})

    def scenario_settings(self) -> dict[str, Any]:
        """The settings of the task itself (every key but a learner's ``ppo.*``/``madqn.*``)."""
        return {k: v for k, v in self.settings if k.split(".")[0] not in LEARNER_SECTIONS}

    def learner_overrides(self, method: Method, seed: int) -> list[str]:
        """``train-rl`` overrides of one learner's run: the scenario's settings, the plan's keys
        of this learner's own table (``ppo.clip`` for the PPO learners; another learner's keys
        are not its), and the seed."""
        section = learner_section(method)
        own = {k: v for k, v in self.settings if k.split(".")[0] == section}
        return ([f"{k}={v}" for k, v in {**self.scenario_settings(), **own}.items()]
                + [f"seed={seed}"])

    @property
    def task(self) -> str:
        """The task's name in marl-eval's file: the scenario's settings."""
        return "uav_aoi" + "".join(f"_{k}={v}" for k, v in self.settings)

    def scaled(self, train_episodes: int | None, eval_episodes: int | None,
               seeds: int | None, methods: Sequence[str] | None) -> Plan:
        """The plan with a smaller (or other) budget from the command line."""
        from dataclasses import replace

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


def learner_section(method: Method) -> str:
    """The config table of one of our learners (``ppo``, ``madqn``), as ``train-rl`` reads it."""
    return learner(method.algo).section


def _fail(where: str, msg: str) -> None:
    raise UserInputError(f"{where}: {msg}")


def _int_at_least(where: str, name: str, value: Any, lo: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value < lo:
        _fail(where, f"{name} = {value!r} is out of range: allowed integers [{lo}, inf]")
    return value


def load_plan(path: str | Path) -> Plan:
    """Read and check a plan file; errors are one line naming the file, the key and the range."""
    p = Path(path)
    data, where = read_toml(p), str(p)
    known = {"name", "title", "methods", "seeds", "eval_seed", "set", "budget"}
    unknown = sorted(set(data) - known)
    if unknown:
        _fail(where, f"unknown key {unknown[0]!r}: known keys are {', '.join(sorted(known))}")
    if not isinstance(data.get("title"), str):
        _fail(where, "title must be a string")
    methods = data.get("methods")
    if (not isinstance(methods, list) or not methods
            or any(not isinstance(m, str) or m not in METHODS for m in methods)):
        _fail(where, f"methods = {methods!r}: expected a non-empty list of {', '.join(METHODS)}")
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
        if m not in METHODS:
            _fail(where, f"budget.per_method.{m}: not a method ({', '.join(METHODS)})")
        _int_at_least(where, f"budget.per_method.{m}", n, 1)
    per_method_seeds = budget.get("per_method_seeds", {})
    for m, n in per_method_seeds.items():
        if m not in METHODS:
            _fail(where, f"budget.per_method_seeds.{m}: not a method ({', '.join(METHODS)})")
        if _int_at_least(where, f"budget.per_method_seeds.{m}", n, 1) > len(seeds):
            _fail(where, f"budget.per_method_seeds.{m} = {n} is out of range: allowed [1,"
                         f" {len(seeds)}] (the plan's seeds)")
    settings = data.get("set", {})
    if not isinstance(settings, dict):
        _fail(where, "set must be a table of scenario (and ppo.* / madqn.* learner) settings")
    settings = flatten(settings)  # "ppo.clip" = 0.3 and [set.ppo] clip = 0.3 are one key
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
        per_method_seeds=tuple(sorted(per_method_seeds.items())))
    try:
        for seed in (plan.eval_seed, *plan.seeds):  # in range: refused before any run starts
            plan.scenario(seed)
        _check_learner_settings(plan)
    except UserInputError as exc:
        _fail(where, str(exc))
    return plan


def _check_learner_settings(plan: Plan) -> None:
    """Resolve every learner's config once (cheap: nothing is built), so that a bad ``ppo.*``
    key or value is refused before any run starts."""
    from rl.train_run import resolve_configs

    for name in plan.methods:
        method = METHODS[name]
        if method.kind == "learner":
            resolve_configs(method.algo, method.preset, None,
                            plan.learner_overrides(method, plan.eval_seed))


def check_learner_keys_used(plan: Plan, where: str) -> None:
    """Refuse a ``ppo.*`` / ``madqn.*`` key of a plan file that no method of the plan reads: it
    is never resolved, so a bad value would pass unchecked. For the file the user gives only:
    the ``plan.toml`` of a ``--methods`` subset keeps the file's keys (its task's name)."""
    used = {learner_section(METHODS[m]) for m in plan.methods if METHODS[m].kind == "learner"}
    for key, _ in plan.settings:
        section = key.split(".")[0]
        if section in LEARNER_SECTIONS and section not in used:
            _fail(where, f"set key {key!r} applies to no method of the plan ({section}.* is"
                         " read by its learners only): drop it")


def dumps_plan(plan: Plan) -> str:
    """The plan as a TOML file that :func:`load_plan` reads back."""
    data: dict[str, Any] = {"name": plan.name, "title": plan.title,
                            "methods": list(plan.methods), "seeds": list(plan.seeds),
                            "eval_seed": plan.eval_seed, "set": dict(plan.settings),
                            "budget": {"train_episodes": plan.train_episodes,
                                       "eval_episodes": plan.eval_episodes,
                                       "per_method": dict(plan.per_method),
                                       "per_method_seeds": dict(plan.per_method_seeds)}}
    return dumps_toml(data)


# --------------------------------------------------------------------------------------------
# One run: train (if the method learns), then evaluate on the common episodes
def evaluate_run(policy, scenario: Scenario, episodes: int, eval_seed: int, run_seed: int,
                 batch_size: int = 64) -> np.ndarray:
    """(K,) average AoI per episode: the environment's stream of ``eval_seed`` (the same episodes
    for every method and run), the policy's own stream of ``run_seed``. With ``run_seed ==
    eval_seed`` this is exactly :func:`rl.evaluate.evaluate`."""
    from rl.core import SwarmCore

    env_rng, _ = episode_rngs(eval_seed)
    _, policy_rng = episode_rngs(run_seed)
    out, cores, left = [], {}, episodes
    while left > 0:
        b = min(batch_size, left)
        if b not in cores:
            cores[b] = SwarmCore(scenario, b)
        cost, _ = run_episodes(policy, cores[b], env_rng, policy_rng)
        out.append(cost.mean(axis=0))
        left -= b
    return np.concatenate(out)


def _heuristic_policy(method: Method):
    from rl.methods import make_heuristic

    return make_heuristic(method.algo)


def _mfg_policy(plan: Plan, out: Path):
    """The equilibrium of the evaluation scenario (solved once per plan with ``solve-mfg``)."""
    from mfg.solver_config import SolverConfig
    from rl.mfg_policy import MFGPolicy, load_solution

    solution = out / "mfg_solution"
    if not (solution / "solution.npz").is_file():
        sets = [f"--set={k}={v}" for k, v in plan.scenario_settings().items()]
        cmd = [sys.executable, "-m", "mfg.cli", *sets, f"--set=seed={plan.eval_seed}",
               "--out", str(solution), "--overwrite"]
        done = subprocess.run(cmd, capture_output=True, text=True, env=child_env())  # ends with us
        if done.returncode:
            tail = done.stderr.strip().splitlines()[-1:] or ["(no output)"]
            raise UserInputError(f"solve-mfg for the MFG controller failed: {tail[0]}")
    return MFGPolicy(load_solution(solution), polling="sample",
                     temperature=SolverConfig().polling_temperature)


def _train_learner(method: Method, plan: Plan, name: str, seed: int, work: Path,
                   resume: bool) -> tuple[Any, list[dict[str, Any]]]:
    from rl.discrete_task import discrete_trainer
    from rl.resume import run_record
    from rl.train_run import make_trainer, resolve_configs, run_config
    from rl.training import train

    torch.set_num_threads(1)  # as train-rl: faster for these small networks, and deterministic
    section = learner_section(method)
    scenario, cfg = resolve_configs(method.algo, method.preset, None,
                                    plan.learner_overrides(method, seed))
    episodes = plan.episodes_for(name)
    build = discrete_trainer if method.discrete else make_trainer
    trainer = build(method.algo, scenario, cfg, episodes)
    if not resume:
        from mfg.runs.config import to_mapping
        write_json(work / "run.json", {"method": name, "algo": method.algo,
                                       "preset": method.preset, "episodes": episodes})
        write_text(work / "learner.toml", dumps_toml({**to_mapping(scenario),
                                                      section: to_mapping(cfg)}))
    rows = train(trainer, episodes, work, checkpoint_every=CHECKPOINT_EVERY, resume=resume,
                 progress=False, record=run_record(name, run_config(method.algo, scenario,
                                                                    cfg)))
    return trainer.policy(method.algo), rows


def _train_benchmarl(method: Method, plan: Plan, name: str, seed: int, work: Path, out: Path
                     ) -> tuple[Any, list[dict[str, Any]]]:
    """A BenchMARL run; a ``sampled`` method reads back the actor its mode-scored sibling
    trained (same algorithm, budget and seed) instead of training it again."""
    try:
        from rl import benchmarl_task
    except ImportError as exc:
        raise UserInputError(f"method {name!r} needs the benchmarl extra (pip install -e"
                             f" '.[benchmarl]'): {exc}") from None
    episodes, scenario = plan.episodes_for(name), plan.scenario(seed)
    sibling = cell_folder(out, method.algo, episodes, seed)
    if method.sampled and (sibling / benchmarl_task.POLICY_FILE).is_file():
        policy = benchmarl_task.load_benchmarl(method.algo, scenario, seed,
                                               sibling / benchmarl_task.POLICY_FILE, work)
        rows = _checked_result(sibling / RESULT, plan, method.algo, seed)["curve"]
        rows = [{"episode": e, "avg_aoi": a} for e, a in rows]
    else:
        policy, rows = benchmarl_task.train_benchmarl(method.algo, scenario, episodes, seed,
                                                      work)
    policy.deterministic = not method.sampled
    return policy, rows


def cell_folder(out: Path, name: str, episodes: int, seed: int) -> Path:
    """The folder of one finished run: ``cells/METHOD__episodes=N__seed=K``."""
    return out / CELLS / f"{name}__episodes={episodes}__seed={seed}"


def run_cell(plan: Plan, name: str, seed: int, out: Path,
             log: Callable[[str], None] = print) -> dict[str, Any]:
    """Train and evaluate one (method, seed), or read it back if it is finished."""
    final = cell_folder(out, name, plan.episodes_for(name), seed)
    if (final / RESULT).is_file():
        return _checked_result(final / RESULT, plan, name, seed)
    if final.exists() or final.is_symlink():
        # a finished run's folder whose result.json was deleted: not finished, so computed
        # again (a folder this tool did not write is refused, one line, and left alone)
        remove_results_folder(final)
    method = METHODS[name]
    work = final.parent / f".{final.name}.training"
    resume = (work / "checkpoint.pt").is_file()
    if not resume:
        remove_results_folder(work)  # a half-made folder of an earlier attempt (ours only)
        write_provenance(work, {**dict(plan.settings), "seed": seed, "method": name}, seed)
    start = time.perf_counter()
    rows: list[dict[str, Any]] = []
    if method.kind == "heuristic":
        policy = _heuristic_policy(method)
    elif method.kind == "mfg":
        policy = _mfg_policy(plan, out)
    elif method.kind == "learner":
        policy, rows = _train_learner(method, plan, name, seed, work, resume)
    else:
        policy, rows = _train_benchmarl(method, plan, name, seed, work, out)
    train_s = time.perf_counter() - start
    if method.discrete:
        from rl.discrete_task import FixedMotion
        policy = FixedMotion(policy, "hover")
    aoi = evaluate_run(policy, plan.scenario(plan.eval_seed), plan.eval_episodes,
                       plan.eval_seed, seed)
    mean, ci = mean_ci95(aoi)
    episodes = plan.episodes_for(name)
    result = {**provenance(plan, name, seed),
              "trained_slots": episodes * plan.scenario(seed).episode_slots,
              "train_seconds": train_s, "avg_aoi_mean": mean, "avg_aoi_ci95": ci,
              "curve": [[r["episode"], r["avg_aoi"]] for r in rows],
              "avg_aoi": aoi.tolist()}
    write_json(work / RESULT, result)
    install_folder(work, final, overwrite=False)
    log(f"{name} seed {seed}: {mean:.3f} ± {ci:.3f} s ({train_s:.0f} s,"
        f" load {os.getloadavg()[0]:.2f})")
    return result


# --------------------------------------------------------------------------------------------
# Aggregation
@dataclass
class Table:
    """Every finished run of a plan: ``aoi[method][seed]`` per-episode average AoI."""

    plan: Plan
    out: Path
    results: dict[str, dict[int, dict[str, Any]]] = field(default_factory=dict)

    def scores(self, method: str) -> np.ndarray:
        """(runs, 1) per-seed mean AoI (one task)."""
        return np.array([[r["avg_aoi_mean"]] for _, r in sorted(self.results[method].items())])

    def episodes(self, method: str) -> np.ndarray:
        """(runs, K) per-episode AoI."""
        return np.array([r["avg_aoi"] for _, r in sorted(self.results[method].items())])

    @cached_property
    def floor_mean(self) -> float:
        """The relaxation floor's mean over the plan's evaluation episodes (rl.floor: the
        episodes every run is scored on)."""
        plan = self.plan
        return relaxation_floor(plan.scenario(plan.eval_seed), plan.eval_episodes,
                                plan.eval_seed).mean


def csv_text(header: Sequence[str], rows: Sequence[Sequence[Any]]) -> str:
    """A CSV table (floats to 6 significant digits), as every seeds and figures file is."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(header)
    for r in rows:
        w.writerow([f"{v:.6g}" if isinstance(v, float) else v for v in r])
    return buf.getvalue()


def samples(table: Table) -> list[Sample]:
    """The plan's finished methods as claim samples (:mod:`compare.claims`), one scenario."""
    scenario = table.plan.scenario(table.plan.eval_seed)
    where = tuple((k, getattr(scenario, k)) for k in SCENARIO_KEYS)
    rest = context(dict(table.plan.settings))
    return [Sample(str(table.out), where, m, table.scores(m)[:, 0], table.plan.episodes_for(m),
                   tuple(tuple((float(e), float(a)) for e, a in r["curve"])
                         for _, r in sorted(table.results[m].items()) if r["curve"]),
                   context=rest, floor=table.floor_mean)
            for m in table.plan.methods if m in table.results]


def provenance(plan: Plan, name: str, seed: int) -> dict[str, Any]:
    """What a run's result.json records of the run that made it, and what every read checks
    against the plan (:func:`_checked_result`): a record copied into another cell, or from a
    plan with other episodes or another scenario, is refused instead of trusted."""
    return {"method": name, "seed": seed, "eval_seed": plan.eval_seed,
            "train_episodes": plan.episodes_for(name), "eval_episodes": plan.eval_episodes,
            "scenario": _plain(plan.scenario_settings())}


def _plain(data: dict[str, Any]) -> dict[str, Any]:
    """Settings as JSON gives them back (so a record compares equal to the plan's)."""
    return json.loads(json.dumps(data, default=str))


def _check_provenance(path: Path, r: dict[str, Any], want: dict[str, Any]) -> None:
    for key, value in want.items():
        if key not in r:
            raise UserInputError(f"run result {str(path)!r} lacks {key} (written before"
                                 " records carried their run): delete its folder to recompute"
                                 " it")
        if r[key] != value:
            shown = "" if key == "scenario" else f" = {r[key]!r}"
            raise UserInputError(f"run result {str(path)!r} is not this cell's: its {key}"
                                 f"{shown} differs from the plan's ({value!r}); it was copied"
                                 " or made by another plan: delete its folder to recompute it")


def _checked_result(path: Path, plan: Plan, name: str, seed: int) -> dict[str, Any]:
    """A run's result.json with every field the aggregation reads, of the right type, made by
    this (method, seed) of this plan (checked on every read: seeds, claims, figures)."""
    r = read_json(path, "run result", ("seed", "train_episodes", "train_seconds", "avg_aoi",
                                       "avg_aoi_mean", "curve"))
    if not isinstance(r, dict):
        raise UserInputError(f"run result {str(path)!r} is not a JSON object")
    _check_provenance(path, r, provenance(plan, name, seed))
    def number(v: Any) -> bool:
        return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)

    ok = (isinstance(r["seed"], int) and isinstance(r["train_episodes"], int)
          and number(r["train_seconds"]) and number(r["avg_aoi_mean"])
          and isinstance(r["avg_aoi"], list) and all(number(v) for v in r["avg_aoi"])
          and isinstance(r["curve"], list)
          and all(isinstance(c, list) and len(c) == 2 and all(number(v) for v in c)
                  for c in r["curve"]))
    if not ok:
        raise UserInputError(f"run result {str(path)!r} is malformed: seed and train_episodes"
                             " must be integers; train_seconds, avg_aoi_mean, avg_aoi[] and"
                             " curve[][2] finite numbers")
    if len(r["avg_aoi"]) != plan.eval_episodes:
        raise UserInputError(f"run result {str(path)!r} holds {len(r['avg_aoi'])} evaluation"
                             f" episodes, not the plan's {plan.eval_episodes}")
    return r


def read_table(out: Path) -> Table:
    """The finished runs of a seeds folder, read back (nothing runs); a folder that is not a
    seeds folder, or holds no finished run, is one line, exit 2."""
    if not (out / "plan.toml").is_file():
        raise UserInputError(f"{str(out)!r} is not a folder of mfaoi-compare seeds (no"
                             " plan.toml)")
    plan = load_plan(out / "plan.toml")
    table = Table(plan, out)
    for name in plan.methods:
        for seed in plan.seeds_for(name):
            cell = cell_folder(out, name, plan.episodes_for(name), seed)
            if (cell / RESULT).is_file():
                table.results.setdefault(name, {})[seed] = _checked_result(cell / RESULT, plan,
                                                                           name, seed)
    if not table.results:
        raise UserInputError(f"{str(out)!r} holds no finished run of its plan")
    return table


# The references each method is compared with: on the full task, and on the discrete variant.
REFERENCES = {False: ("mfhppo", "madqn", "greedy", "rstd"), True: ("mfhppo-hover", "greedy-hover")}


def write_aggregate(table: Table, out: Path) -> str:
    """Write the per-run CSV, the IQM table, the probabilities of improvement, the paired
    episode-level CIs, the marl-eval JSON and the training-curve figure; return report.md."""
    plan, methods = table.plan, [m for m in table.plan.methods if m in table.results]
    seeds_rows = [[m, s, r["train_episodes"], r["avg_aoi_mean"], r["avg_aoi_ci95"],
                   run_seconds(out, m, r)] for m in methods for s, r in
                  sorted(table.results[m].items())]
    write_text(out / "seeds.csv", csv_text(("method", "seed", "train_episodes", "avg_aoi_mean",
                                            "avg_aoi_ci95_episodes", "train_seconds"),
                                           seeds_rows))
    iqm_rows = []
    floor = table.floor_mean
    for m in methods:
        sc = table.scores(m)
        q, mu = iqm_interval(sc), mean_interval(sc)
        iqm_rows.append([m, len(sc), plan.episodes_for(m), q.value, q.low, q.high, mu.value,
                         mu.low, mu.high, " ".join(f"{v:.3f}" for v in sc[:, 0]),
                         q.value / floor])
    write_text(out / "iqm.csv", csv_text(("method", "runs", "train_episodes", "iqm", "iqm_low",
                                          "iqm_high", "mean", "mean_low", "mean_high",
                                          "per_seed_means", "iqm_over_floor"), iqm_rows))
    poi_rows, paired_rows = [], []
    for m in methods:
        for r in REFERENCES[METHODS[m].discrete]:
            if r == m or r not in table.results:
                continue
            p = probability_of_improvement(table.scores(m), table.scores(r))
            poi_rows.append([m, r, p.value, p.low, p.high])
            diff = table.episodes(m).mean(axis=0) - table.episodes(r).mean(axis=0)
            d, h = mean_ci95(diff)
            paired_rows.append([m, r, d, h])
    write_text(out / "improvement.csv",
               csv_text(("method", "over", "p_improvement", "low", "high"), poi_rows))
    write_text(out / "paired.csv",
               csv_text(("method", "minus", "mean_difference_s", "ci95_s"), paired_rows))
    # marl-eval aggregates only equal numbers of runs: methods with fewer seeds stay out
    # one marl-eval task per problem: the full task and its discrete (hovering) variant
    complete = [m for m in methods if len(table.results[m]) == len(plan.seeds)]
    tasks: dict[str, dict[str, Any]] = {}
    for m in complete:
        task = plan.task + ("_discrete_hover" if METHODS[m].discrete else "")
        tasks.setdefault(task, {})[m] = {s: (r["avg_aoi"], r["trained_slots"])
                                         for s, r in table.results[m].items()}
    write_marl_eval(out / "marl_eval.json", tasks)
    curves = [[m, s, int(e), a] for m in methods for s, r in sorted(table.results[m].items())
              for e, a in r["curve"]]
    write_text(out / "curves.csv",
               csv_text(("method", "seed", "episode", "train_avg_aoi"), curves))
    if curves:
        plot_curves(out / "training_curves.png", table)
    else:  # an earlier run's figure would show methods this report does not hold
        (out / "training_curves.png").unlink(missing_ok=True)
    return (report_markdown(table, iqm_rows, poi_rows, paired_rows) + "\n"
            + claims_markdown(claim_rows(samples(table)), sources=False))


def plot_seed_curves(ax, runs: Sequence[Sequence[Sequence[float]]], label: str,
                     **style: Any) -> Any:
    """One learner's training curves over seeds on ``ax``: the median training AoI per episode
    (over the episodes every seed reached), the band between the lowest and highest seed and
    the interquartile band; ``style`` (colour, dashes) goes to the median's line, returned."""
    n = min(len(c) for c in runs)
    ep = np.array([c[0] for c in runs[0][:n]])
    y = np.array([[c[1] for c in run[:n]] for run in runs])
    seeds = f"{len(runs)} seed{'s' if len(runs) > 1 else ''}"
    marker = style.pop("marker", "o")  # a curve of one or two points shows as its markers
    line, = ax.plot(ep, np.median(y, axis=0), marker=marker if n < 3 else None,
                    label=f"{label} ({seeds})", **style)
    ax.fill_between(ep, y.min(axis=0), y.max(axis=0), color=line.get_color(), alpha=0.12)
    ax.fill_between(ep, *np.percentile(y, [25, 75], axis=0), color=line.get_color(),
                    alpha=0.25)
    return line


def plot_curves(path: Path, table: Table) -> None:
    """Fig. 4 over seeds: the median training AoI per episode and the band between the lowest
    and highest seed (and the interquartile band), one colour per learner."""
    from mfg.plots import MARKERS, note_coinciding, save_figure, subplots

    fig, ax = subplots(figsize=(7, 4.2), constrained_layout=True)
    medians = {}
    for k, m in enumerate(m for m in table.plan.methods if not METHODS[m].sampled):
        # (a sampled method is the same training as its mode-scored sibling)
        runs = [r["curve"] for r in table.results.get(m, {}).values() if r["curve"]]
        if runs:
            # each its own marker, every other one a larger ring drawn on top: one-batch
            # learners (MAPPO, IPPO) are single points that would otherwise hide one another
            ring = k % 2 == 1
            line = plot_seed_curves(ax, runs, METHODS[m].label,
                                    marker=MARKERS[k % len(MARKERS)], ms=10 if ring else 6,
                                    mfc="none" if ring else None, zorder=3 if ring else 2)
            medians[METHODS[m].label] = line.get_ydata()
    ax.set_xlabel("training episode")
    ax.set_ylabel("training average AoI [s]")
    ax.set_title("Training curves: median over seeds, IQR and min-max bands")
    ax.legend(fontsize=8)
    note_coinciding(ax, medians, "s")  # compares curves of the same length only
    save_figure(fig, path)


def report_markdown(table: Table, iqm_rows, poi_rows, paired_rows) -> str:
    """The report's tables: IQM and mean over seeds, improvement and paired CIs."""
    plan = table.plan
    lines = [f"# {plan.title}", "",
             f"Scenario: {', '.join(f'{k} = {v}' for k, v in plan.settings) or 'defaults'};"
             f" training seeds {', '.join(map(str, plan.seeds))}; every run evaluated on the"
             f" same {plan.eval_episodes} episodes of seed {plan.eval_seed} (common random"
             " numbers).", "",
             "## Average AoI over seeds [s] (lower is better)", "",
             "IQM and mean over the per-seed means with stratified-bootstrap 95% CIs"
             " (compare/stats.py); the IQM as a ratio to the relaxation floor of the same"
             f" episodes, {table.floor_mean:.3f} s (every poll succeeds, I refreshes per slot,"
             " oldest first: no policy scores below it; rl/floor.py).", "",
             "| method | runs | training episodes | IQM [95% CI] | IQM / floor |"
             " mean [95% CI] | per-seed means |",
             "|---|---|---|---|---|---|---|"]
    for m, runs, eps, q, ql, qh, mu, ml, mh, per, ratio in iqm_rows:
        lines.append(f"| {METHODS[m].label} (`{m}`) | {runs} | {eps} | {q:.3f} [{ql:.3f},"
                     f" {qh:.3f}] | {ratio:.3f} | {mu:.3f} [{ml:.3f}, {mh:.3f}] | {per} |")
    if poi_rows:
        lines += ["", "## Probability of improvement and paired episode-level differences", "",
                  "P(a run of the method scores below a run of the reference), stratified-"
                  "bootstrap 95% CI; and the paired difference of the per-episode AoI (each"
                  " episode averaged over the method's seeds), mean ± 95% t-CI over the common"
                  " episodes.", "",
                  "| method | reference | P(improvement) [95% CI] | paired difference, s |",
                  "|---|---|---|---|"]
        paired = {(m, r): (d, h) for m, r, d, h in paired_rows}
        for m, r, p, lo, hi in poi_rows:
            d, h = paired[(m, r)]
            lines.append(f"| `{m}` | `{r}` | {p:.2f} [{lo:.2f}, {hi:.2f}] | {d:+.3f} ± {h:.3f} |")
    return "\n".join(lines) + "\n"


def environment_line() -> str:
    """The machine, Python and the load, for the page."""
    return (f"{platform.machine()} ({os.cpu_count()} CPUs), Python {platform.python_version()},"
            f" load {os.getloadavg()[0]:.2f} at the end")


@dataclass(frozen=True)
class Workers:
    """How the runs are spread: ``count`` at a time on ``backend`` (compare.seed_pool); one on
    ``local`` runs them one after another in this process."""

    backend: str = "local"
    count: int = 1
    ray_address: str | None = None


def unfinished(plan: Plan, out: Path) -> list[tuple[str, int]]:
    """The plan's (method, seed) runs without a result yet."""
    return [(name, seed) for name in plan.methods for seed in plan.seeds_for(name)
            if not (cell_folder(out, name, plan.episodes_for(name), seed) / RESULT).is_file()]


def collect(plan: Plan, out: Path, log: Callable[[str], None] = print,
            workers: Workers = Workers()) -> Table:
    """Run (or read back) every (method, seed) of the plan: one at a time here, or the
    unfinished ones on ``workers`` first."""
    if workers.backend == "ray" or workers.count > 1:
        from compare.seed_pool import run_parallel

        run_parallel(plan, out, unfinished(plan, out), workers.backend, workers.count,
                     workers.ray_address, log)
    table = Table(plan, out)
    for name in plan.methods:
        for seed in plan.seeds_for(name):
            table.results.setdefault(name, {})[seed] = run_cell(plan, name, seed, out, log)
    return table


def run_seconds(out: Path, method: str, result: dict[str, Any]) -> float:
    """A run's training time over all its sessions: a resumed learner's iterations are summed
    from its metrics.csv (``train_seconds`` is the last session's wall time only)."""
    metrics = cell_folder(out, method, result["train_episodes"], result["seed"]) / "metrics.csv"
    if METHODS[method].kind != "learner" or not metrics.is_file():
        return float(result["train_seconds"])
    try:
        rows = csv.DictReader(metrics.read_text(encoding="utf-8").splitlines())
        return float(sum(float(r["seconds"]) for r in rows))
    except (KeyError, TypeError, ValueError, UnicodeDecodeError):
        raise UserInputError(f"{str(metrics)!r} is malformed: expected a CSV with a numeric"
                             " 'seconds' column") from None


def full_budget_markdown(table: Table, full_path: Path, full: Plan) -> str:
    """How to run ``full`` (the plan of ``full_path``: the same task at the paper's budget) on a
    Ray cluster, and the CPU time it would take at this page's seconds per training episode."""
    learners = [m for m in full.methods if full.episodes_for(m)]
    if not learners:
        return ""
    hours, unknown = 0.0, []
    for name in learners:
        runs = table.results.get(name, {})
        per_episode = [run_seconds(table.out, name, r) / r["train_episodes"]
                       for r in runs.values() if r["train_episodes"]]
        if not per_episode:
            unknown.append(f"`{name}`")
            continue
        hours += (sum(per_episode) / len(per_episode) * full.episodes_for(name)
                  * len(full.seeds_for(name)) / 3600)
    budgets = ", ".join(f"`{m}` {full.episodes_for(m)} × {len(full.seeds_for(m))}"
                        for m in learners)
    missing = f" (without {', '.join(unknown)}: not run here)" if unknown else ""
    cpu_hours = f"{hours:.1f}" if hours < 10 else f"{hours:.0f}"
    return (f"The paper's budget ({budgets}; training episodes × seeds) is `{full_path}`; on a"
            " Ray cluster whose nodes have this package installed (docs/sweeps.md):\n\n"
            f"    mfaoi-compare seeds {full_path} --out results/seeds_{full.name}"
            " --backend ray --ray-address auto\n\n"
            f"At this page's seconds per training episode (measured at the load above) that is"
            f" about {cpu_hours} CPU-hours{missing}, one core per run.\n")


def budget_markdown(table: Table, command: str, wall: float) -> str:
    """What made the page: command, budget per method, machine, and the time the runs took."""
    plan = table.plan
    train_s = sum(run_seconds(table.out, m, r) for m, runs in table.results.items()
                  for r in runs.values())
    budgets = ", ".join(f"`{m}` {plan.episodes_for(m)} episodes × {len(table.results[m])}"
                        f" seed{'s' if len(table.results[m]) > 1 else ''}"
                        for m in plan.methods if m in table.results)
    return (f"Made by `{command}`.\n\n"
            f"Budget (training episodes × training seeds): {budgets}. The paper trains for"
            " 3000 episodes.\n\n"
            f"Machine: {environment_line()}, torch {torch.__version__}. Training took"
            f" {train_s / 60:.1f} min of wall time in all, summed over the runs (our learners'"
            " iterations over every session of a resumed run, BenchMARL's runs and the MFG"
            " solve; evaluations not included); this invocation"
            f" {wall:.0f} s (finished runs are read back, not redone).\n\n"
            "marl-eval's protocol asks for 10× the evaluation episodes in `absolute_metrics`;"
            " every run here is evaluated once, so they hold the same episodes as `step_0`."
            " marl-eval aggregates higher-is-better: use `neg_avg_aoi`.\n")


PUBLISHED = {"report.md": "{name}.md", "training_curves.png": "{name}_curves.png",
             "seeds.csv": "{name}.csv", "iqm.csv": "{name}_iqm.csv",
             "improvement.csv": "{name}_improvement.csv", "paired.csv": "{name}_paired.csv",
             "curves.csv": "{name}_curves.csv", "marl_eval.json": "{name}_marl_eval.json"}


def publish(out: Path, docs: Path, name: str) -> list[Path]:
    """Copy the aggregate (not the runs) into ``docs`` as ``NAME.md`` and its files."""
    docs.mkdir(parents=True, exist_ok=True)
    written = []
    for src, dst in PUBLISHED.items():
        if not (out / src).is_file():
            continue
        text = (out / src).read_bytes()
        if src == "report.md":
            text = text.replace(b"](training_curves.png)",
                                f"]({name}_curves.png)".encode())
        target = docs / dst.format(name=name)
        target.write_bytes(text)
        written.append(target)
    return written


def run_plan(plan: Plan, out: Path, log: Callable[[str], None] = print,
             command: str = "", workers: Workers = Workers(),
             full_plan: tuple[Path, Plan] | None = None) -> str:
    """Every run of the plan, then the aggregate files; returns the report's Markdown (with the
    command and cost of ``full_plan``, the same plan at the paper's budget, when given)."""
    out.mkdir(parents=True, exist_ok=True)
    write_text(out / "plan.toml", dumps_plan(plan))
    start = time.perf_counter()
    table = collect(plan, out, log, workers)
    body = write_aggregate(table, out)
    head, _, rest = body.partition("\n\n")
    figure = "\n![training curves](training_curves.png)\n" if (
        out / "training_curves.png").is_file() else ""
    full = "" if full_plan is None else full_budget_markdown(table, *full_plan)
    full += "\n" if full else ""
    text = (head + "\n\n" + budget_markdown(table, command, time.perf_counter() - start)
            + "\n" + full + rest + figure)
    write_text(out / "report.md", text)
    return text


# --------------------------------------------------------------------------------------------
# ``mfaoi-compare seeds``
def add_seeds_parser(sub) -> None:
    """Add ``mfaoi-compare seeds`` to the subcommands."""
    p = sub.add_parser("seeds", help="every method over training seeds on common episodes:"
                       " IQM, bootstrap CIs, probability of improvement, marl-eval JSON",
                       description="Train every method of a plan over its training seeds, each"
                       " run evaluated on the same common-random-number episodes, and write a"
                       " report into --out: per-seed means, interquartile means with"
                       " stratified-bootstrap 95% CIs, probability of improvement, paired CIs,"
                       " the paper's claims with verdicts, training curves with bands, and the"
                       " raw results as marl-eval JSON. Rerunning the same command resumes.")
    p.add_argument("plan", metavar="PLAN.toml", help="a plan file (experiments/seeds/*.toml)")
    p.add_argument("--out", required=True, metavar="DIR",
                   help="results folder; rerunning the same command resumes it")
    p.add_argument("--train-episodes", type=int, help="every learner's training episodes"
                   " (default: the plan's)")
    p.add_argument("--eval-episodes", type=int, help="evaluation episodes (default: the plan's)")
    add_renamed_option(p, "--num-seeds", "--seeds", type=int, metavar="N",
                       help="only the plan's first N seeds")
    p.add_argument("--methods", help="comma-separated subset of the plan's methods")
    p.add_argument("--docs", nargs="?", const=DOCS_DIR, metavar="DIR",
                   help="also copy the report and its files (not the runs) into DIR (default"
                   f" {DOCS_DIR}) as seeds_NAME.md, seeds_NAME_*.csv|png|json")
    p.add_argument("--workers", type=int, default=WORKERS, metavar="N",
                   help="training runs at a time, each a child process (local), or the CPUs of"
                   f" the local Ray instance (ray without --ray-address). Default {WORKERS}:"
                   " one run after another in this process")
    p.add_argument("--backend", choices=BACKENDS, default="local",
                   help="local (default) or ray: one Ray task per training run (pip install -e"
                   " '.[ray]')")
    p.add_argument("--ray-address", metavar="ADDR", help="join this Ray cluster (e.g. auto or"
                   " HOST:6379); without it --backend ray starts a local instance")


def paper_budget_plan(path: Path, plan: Plan) -> tuple[Path, Plan] | None:
    """The plan of the same name beside ``path`` (``sensors400.toml`` for
    ``sensors400_here.toml``) when ``path`` is a reduced-budget copy of it (same task), read
    now so that an edit during the runs cannot break the page; else None."""
    full = path.with_name(f"{plan.name}.toml")
    if full.resolve() == path.resolve() or not full.is_file():
        return None
    try:
        other = load_plan(full)
    except UserInputError:
        return None
    same_task = other.settings == plan.settings and other.eval_seed == plan.eval_seed
    return (full, other) if same_task and other.name == plan.name else None


def short_summary(report: str, page: Path) -> str:
    """What ``seeds`` prints: the page's title, each method's IQM with its CI (the first table
    of the page), and where the whole report is; not the page's 60 table lines."""
    lines = report.splitlines()
    title = next((line.lstrip("# ") for line in lines if line.startswith("# ")), "seeds")
    start = next((i for i, line in enumerate(lines) if line.startswith("## Average AoI")),
                 None)
    rows = []
    if start is not None:
        for line in lines[start + 1:]:
            if line.startswith("## "):
                break
            cells = [c.strip() for c in line.strip("|").split("|")]
            if line.startswith("|") and len(cells) >= 4 and not set(cells[0]) <= {"-"} \
                    and cells[0] != "method":
                rows.append(f"  {cells[0]}: IQM {cells[3]} s ({cells[1]} runs, {cells[2]}"
                            " training episodes)")
    return "\n".join([title, "Average AoI over seeds, IQM [95% CI] (lower is better):", *rows,
                      f"The whole report (paired differences, claims, curves): {page}"])


def cmd_seeds(args) -> int:
    """``mfaoi-compare seeds``: check the input, run the plan, write the report."""
    plan = load_plan(args.plan)
    check_learner_keys_used(plan, args.plan)
    for name, value, lo in (("--train-episodes", args.train_episodes, 1),
                            ("--eval-episodes", args.eval_episodes, 2),
                            ("--num-seeds", args.num_seeds, 2)):
        if value is not None and value < lo:
            raise UserInputError(f"{name} = {value} is out of range: allowed [{lo}, inf]")
    if not 1 <= args.workers <= MAX_WORKERS:
        raise UserInputError(f"--workers = {args.workers} is out of range: allowed [1,"
                             f" {MAX_WORKERS}]")
    if args.ray_address and args.backend != "ray":
        raise UserInputError("--ray-address needs --backend ray")
    methods = args.methods.split(",") if args.methods else None
    if methods and (any(m not in plan.methods for m in methods)
                    or len(set(methods)) != len(methods)):
        raise UserInputError(f"--methods {args.methods!r}: expected some of"
                             f" {', '.join(plan.methods)}, each once")
    plan = plan.scaled(args.train_episodes, args.eval_episodes, args.num_seeds, methods)
    check_evaluation_memory(plan.scenario(plan.eval_seed), plan.eval_episodes,
                            "mfaoi-compare seeds")  # before any run trains
    out = Path(args.out)
    if out.exists() and not (out / "plan.toml").is_file() and any(out.iterdir()):
        raise UserInputError(f"--out {str(out)!r} is not a seeds folder: choose another")
    if (out / "plan.toml").is_file():
        old = read_toml(out / "plan.toml")
        same = (old.get("name") == plan.name and flatten(old.get("set", {})) == dict(plan.settings)
                and old.get("eval_seed") == plan.eval_seed
                and old.get("budget", {}).get("eval_episodes") == plan.eval_episodes)
        if not same:
            raise UserInputError(f"--out {str(out)!r} holds plan {old.get('name')!r} with other"
                                 " settings or evaluation episodes: choose another folder")
    options = [(f"--{k.replace('_', '-')}", v) for k, v in vars(args).items()
               if k in ("train_episodes", "eval_episodes", "num_seeds", "methods", "docs",
                        "ray_address") and v is not None]
    options += [(k, v) for k, v, default in (("--workers", args.workers, WORKERS),
                                             ("--backend", args.backend, "local"))
                if v != default]
    command = " ".join(["mfaoi-compare seeds", args.plan, "--out", args.out,
                        *(f"{k} {v}" for k, v in options)])
    with out_lock(out):
        text = run_plan(plan, out, command=command,
                        workers=Workers(args.backend, args.workers, args.ray_address),
                        full_plan=paper_budget_plan(Path(args.plan), plan))
        print(short_summary(text, out / "report.md"))
        if args.docs:
            for path in publish(out, Path(args.docs), f"seeds_{plan.name}"):
                print(f"wrote {path}")
    return 0
