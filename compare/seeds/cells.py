"""One cell of a multi-seed plan: a (method, seed) run made by the one run API
(:func:`rl.run_api.run`: trained where the method learns, evaluated with common random numbers)
on the common episodes of the plan's evaluation seed,
into ``cells/METHOD__episodes=N__seed=K/`` with its ``result.json`` (the record that tables,
claims and figures read back, checked against the plan on every read).
"""

from __future__ import annotations

import json
import math
import os
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from compare.engine import equilibrium
from compare.seeds.plan import Plan
from compare.stats import mean_ci95
from mfg.runs.config import UserInputError, check_regular_file, dumps_toml, to_mapping
from mfg.runs.results import (
    install_folder,
    read_json,
    remove_results_folder,
    write_json,
    write_provenance,
    write_text,
)
from mfg.solution_file import has_solution, load_solution, solved_config
from rl.methods import Kind, Variant, learner, variant
from rl.run_api import (
    BenchmarlRun,
    Budget,
    Evaluation,
    Flight,
    Inputs,
    benchmarl_module,
    run,
)
from rl.train_run import LearnerRun, resolve_configs

CELLS = "cells"
RESULT = "result.json"
CHECKPOINT_EVERY = 100


@dataclass(frozen=True)
class Cell:
    """One (method, seed) run of a plan being made: its results folder ``out``, the training
    folder ``work`` and whether a checkpoint there is continued."""

    plan: Plan
    name: str
    seed: int
    out: Path
    work: Path
    resume: bool

    @property
    def method(self) -> Variant:
        """The registry's variant of the cell's method (rl.methods.VARIANTS)."""
        return variant(self.name)

    @property
    def episodes(self) -> int:
        """The cell's training episodes (0 for a method that does not train)."""
        return self.plan.episodes_for(self.name)


def _heuristic_inputs(cell: Cell) -> Inputs:
    return Inputs()


def _mfg_inputs(cell: Cell) -> Inputs:
    """The equilibrium of the evaluation scenario under the plan's ``solver.*`` settings,
    solved once per plan (per evaluation seed) in process into :func:`solution_folder`
    (a folder an earlier ``solve-mfg`` run wrote there is read as it is)."""
    plan = cell.plan
    eval_seed = plan.eval_seed_of(cell.seed)
    solution = solution_folder(cell.out, plan, eval_seed)
    wanted = plan.solver_settings()
    if not has_solution(solution):  # solved in process, once per settings (equilibrium.py)
        scenario, solver = equilibrium.configs(
            {**plan.scenario_settings(), "seed": eval_seed},
            {k.split(".", 1)[1]: v for k, v in wanted.items()})
        equilibrium.solve_into(solution, scenario, solver)
    _, parts = solved_config(solution, f"{solution} has no config.toml")
    solver = parts["solver"]  # fly the model it was solved with (solver.polling)
    for key, value in wanted.items():
        if getattr(solver, key.split(".", 1)[1]) != value:
            raise UserInputError(f"{str(solution)!r} was solved with {key} ="
                                 f" {getattr(solver, key.split('.', 1)[1])!r}, not the plan's"
                                 f" {value!r}: delete it to solve it again")
    return Inputs(flight=Flight(load_solution(solution), solver))


def solution_folder(out: Path, plan: Plan, eval_seed: int) -> Path:
    """The MFG controller's shared solve, keyed by the plan's ``solver.*`` settings (and by
    the evaluation seed under ``evaluation = "per_seed"``): ``mfg_solution/`` for the defaults
    (as before solver settings reached it), ``mfg_solution__polling=matching/``,
    ``mfg_solution__seed=3/`` and the like otherwise."""
    parts = [f"{k.split('.', 1)[1]}={v}" for k, v in plan.solver_settings().items()]
    if plan.evaluation != "common":
        parts.append(f"seed={eval_seed}")
    return out / "__".join(["mfg_solution", *parts])


def _learner_inputs(cell: Cell) -> Inputs:
    """One of our learners trained by train-rl's driver (:func:`rl.train_run.run_training`)
    on the plan's scenario with the cell's seed; its checkpoints in ``cell.work``."""
    method = cell.method
    entry = learner(method.algo)  # looked up once: the settings, the run and its trainer
    scenario, cfg = resolve_configs(entry, method.preset,
                                    settings=cell.plan.learner_settings(method, cell.seed))
    if not cell.resume:
        write_json(cell.work / "run.json", {"method": cell.name, "algo": method.algo,
                                            "preset": method.preset, "episodes": cell.episodes})
        write_text(cell.work / "learner.toml", dumps_toml({
            **to_mapping(scenario), entry.section: to_mapping(cfg)}))
    final = cell_folder(cell.out, cell.name, cell.episodes, cell.seed)
    run = LearnerRun(entry, method.preset, scenario, cfg, cell.episodes,
                     cell.plan.eval_episodes, out=final, work=cell.work, resume=cell.resume,
                     discrete=method.discrete, name=cell.name, prog="mfaoi-compare seeds",
                     resume_hint="rerun the same command to continue")
    return Inputs(training=run, checkpoint_every=CHECKPOINT_EVERY)


def _benchmarl_inputs(cell: Cell) -> Inputs:
    """A BenchMARL run; a ``sampled`` method reads back the actor its mode-scored sibling
    trained (same algorithm, budget and seed) instead of training it again."""
    method, seed = cell.method, cell.seed
    policy_file = benchmarl_module(cell.name).POLICY_FILE
    sibling = cell_folder(cell.out, method.algo, cell.episodes, seed)
    _, ppo = resolve_configs(  # a matched batch follows the plan's own MF-HPPO (ppo.*)
        "mfhppo", "default", settings=cell.plan.learner_settings(variant("mfhppo-hover"), seed))
    if method.sampled and (sibling / policy_file).is_file():
        curve = checked_result(sibling / RESULT, cell.plan, method.algo, seed)["curve"]
        return Inputs(benchmarl=BenchmarlRun(cell.work, ppo, sibling / policy_file, tuple(
            {"episode": e, "avg_aoi": a} for e, a in curve)))
    return Inputs(benchmarl=BenchmarlRun(cell.work, ppo))


# What each kind of method needs from a cell for the run API (rl.run_api.Inputs).
CELL_INPUTS: dict[Kind, Callable[[Cell], Inputs]] = {
    Kind.HEURISTIC: _heuristic_inputs, Kind.MFG: _mfg_inputs,
    Kind.LEARNER: _learner_inputs, Kind.BENCHMARL: _benchmarl_inputs}


def cell_folder(out: Path, name: str, episodes: int, seed: int) -> Path:
    """The folder of one finished run: ``cells/METHOD__episodes=N__seed=K``."""
    return out / CELLS / f"{name}__episodes={episodes}__seed={seed}"


def provenance(plan: Plan, name: str, seed: int) -> dict[str, Any]:
    """What a run's result.json records of the run that made it, and what every read checks
    against the plan (:func:`checked_result`): a record copied into another cell, or from a
    plan with other episodes or another scenario, is refused instead of trusted."""
    record = {"method": name, "seed": seed, "eval_seed": plan.eval_seed_of(seed),
              "train_episodes": plan.episodes_for(name), "eval_episodes": plan.eval_episodes,
              "scenario": _plain(plan.scenario_settings())}
    if variant(name).kind is Kind.MFG and plan.solver_settings():  # old records: no such key
        record["solver"] = _plain(plan.solver_settings())
    if plan.evaluation != "common":  # likewise: a record without it was scored on eval_seed's
        record["evaluation"] = plan.evaluation
    return record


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


def has_result(cell: Path) -> bool:
    """Whether ``cell`` holds its ``result.json`` (a finished run). One that is there but is
    not a regular file (a FIFO, a link to a device or to nothing, a folder) is refused, one
    line naming it, instead of counting the run as missing."""
    path = cell / RESULT
    if not (path.exists() or path.is_symlink()):
        return False
    check_regular_file(path, "run result")
    return True


MEAN_RTOL = 1e-9  # avg_aoi_mean against the mean of its avg_aoi list (float summation order)


def check_self_consistent(path: Path, r: dict[str, Any]) -> None:
    """A result against itself: every age >= 0, and the mean it records is its list's."""
    ages = [r["avg_aoi_mean"], *r["avg_aoi"], *(c[1] for c in r["curve"])]
    if min(ages, default=0.0) < 0:
        raise UserInputError(f"run result {str(path)!r} holds a negative age"
                             f" ({min(ages):.6g} s): ages are >= 0; delete its folder to"
                             " recompute it")
    if r["avg_aoi"]:
        mean = math.fsum(r["avg_aoi"]) / len(r["avg_aoi"])
        if not math.isclose(r["avg_aoi_mean"], mean, rel_tol=MEAN_RTOL, abs_tol=1e-12):
            raise UserInputError(f"run result {str(path)!r}: avg_aoi_mean ="
                                 f" {r['avg_aoi_mean']:.6g} is not the mean of its avg_aoi"
                                 f" list ({mean:.6g}): delete its folder to recompute it")


def checked_result(path: Path, plan: Plan, name: str, seed: int) -> dict[str, Any]:
    """A run's result.json with every field the aggregation reads, of the right type, made by
    this (method, seed) of this plan (checked on every read: seeds, claims, figures)."""
    r = read_json(path, "run result", ("seed", "train_episodes", "train_seconds", "avg_aoi",
                                       "avg_aoi_mean", "curve"))
    if not isinstance(r, dict):
        raise UserInputError(f"run result {str(path)!r} is not a JSON object")
    want = provenance(plan, name, seed)
    if r.get("evaluation", "common") != plan.evaluation:
        raise UserInputError(f"run result {str(path)!r} is not this cell's: it was evaluated"
                             f" {r.get('evaluation', 'common')}, the plan says"
                             f" {plan.evaluation}: delete its folder to recompute it")
    if variant(name).kind is Kind.MFG and r.get("solver", {}) != want.get("solver", {}):
        raise UserInputError(f"run result {str(path)!r} is not this cell's: it was solved with"
                             f" solver settings {r.get('solver', {})!r}, the plan says"
                             f" {want.get('solver', {})!r}: delete its folder to recompute it")
    _check_provenance(path, r, want)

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
    check_self_consistent(path, r)
    return r


def run_cell(plan: Plan, name: str, seed: int, out: Path,
             log: Callable[[str], None] = print) -> dict[str, Any]:
    """Train and evaluate one (method, seed), or read it back if it is finished."""
    final = cell_folder(out, name, plan.episodes_for(name), seed)
    if has_result(final):
        return checked_result(final / RESULT, plan, name, seed)
    if final.exists() or final.is_symlink():
        # a finished run's folder whose result.json was deleted: not finished, so computed
        # again (a folder this tool did not write is refused, one line, and left alone)
        remove_results_folder(final)
    work = final.parent / f".{final.name}.training"
    resume = (work / "checkpoint.pt").is_file()
    if not resume:
        remove_results_folder(work)  # a half-made folder of an earlier attempt (ours only)
        write_provenance(work, {**dict(plan.settings), "seed": seed, "method": name}, seed)
    cell = Cell(plan, name, seed, out, work, resume)
    start = time.perf_counter()
    inputs = CELL_INPUTS[cell.method.kind](cell)  # the MFG controller's solve included
    prepare_s = time.perf_counter() - start
    # the episodes of the run's evaluation seed (the plan's common one, or its own); the
    # policy's own randomness of the run's
    eval_seed = plan.eval_seed_of(seed)
    trained_on = inputs.training.scenario if inputs.training else plan.scenario(seed)
    record = run(name, trained_on, Budget(cell.episodes, plan.eval_episodes), seed,
                 Evaluation(eval_seed, policy_seed=seed, scenario=plan.scenario(eval_seed)),
                 inputs)
    train_s = prepare_s + record.train_seconds
    aoi = record.result.avg_aoi
    mean, ci = mean_ci95(aoi)
    episodes = plan.episodes_for(name)
    result = {**provenance(plan, name, seed),
              "trained_slots": episodes * plan.scenario(seed).episode_slots,
              "train_seconds": train_s, "avg_aoi_mean": mean, "avg_aoi_ci95": ci,
              "curve": record.curve, "avg_aoi": aoi.tolist()}
    write_json(work / RESULT, result)
    install_folder(work, final, overwrite=False)
    log(f"{name} seed {seed}: {mean:.3f} ± {ci:.3f} s ({train_s:.0f} s,"
        f" load {os.getloadavg()[0]:.2f})")
    return result
