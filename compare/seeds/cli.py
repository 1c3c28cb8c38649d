"""Multi-seed comparisons: every method trained (where it learns) with several seeds, every run
evaluated on the *same* common-random-number episodes, and the statistics over seeds.

A plan file (``experiments/seeds/*.toml``) names the methods, the training seeds, the scenario
and the budget::

    title = "Paper scale (I = 20, J = 100), over seeds"
    methods = ["rstd", "greedy", "mfhppo", "madqn"]
    seeds = [0, 1, 2, 3, 4]
    eval_seed = 0                 # the evaluation episodes and the sensor layout they use
    evaluation = "common"         # every run on eval_seed's episodes; "per_seed": run k on
                                  # seed k's (as a sweep's cells), every method's run k alike
    [set]                         # scenario settings (train-rl --set keys), and a method's
    num_uavs = 20                 # own: "ppo.clip" (the PPO learners), "solver.polling" =
                                  # "matching" (the MFG controller's solve and flight)
    [grid]                        # optional: one seeds folder per point, DIR/NAME__KEY=V/
    num_sensors = [100, 200]      # (the figures and claims read DIR as a whole)
    figures = ["fig3b"]           # optional (fig3a, fig3b, fig4): drawn into DIR at the end
    [budget]
    train_episodes = 3000         # learners, unless [budget.per_method] says otherwise
    eval_episodes = 100
    [budget.per_method]
    madqn = 1000
    [budgets.here]                # --budget here: a named budget in the same file
    train_episodes = 400          # replaces [budget]'s keys (per_method as a whole);
    title = "..., reduced budget" # methods = [...] may run a subset of the plan's

Run ``k`` of a method trains on the scenario with ``seed = k`` (its training episodes, initial
weights *and* sensor layout), then is evaluated on the episodes of ``eval_seed`` (environment
stream of that seed: the same starts, ages, noise and poll outcomes for every method and run)
with the policy's own randomness from seed ``k``; a controller that does not learn differs
between runs only by that randomness (none for the deterministic ones). Methods are one
registry, :data:`rl.methods.VARIANTS`.

Layout of ``--out DIR``: ``plan.toml`` (as read), ``cells/METHOD__episodes=N__seed=K/`` (one
finished run: provenance, ``metrics.csv`` and ``checkpoint.pt`` for learners, ``result.json``
last), ``mfg_solution/`` (the MFG controller's solution; ``mfg_solution__polling=matching/``
under ``solver.*`` settings), and the aggregate: ``seeds.csv`` (per
run), ``iqm.csv``, ``improvement.csv``, ``paired.csv``, ``marl_eval.json``, ``curves.csv``,
``training_curves.png`` and ``report.md``. A run trains in
``cells/.METHOD__episodes=N__seed=K.training/`` (checkpointed every ``checkpoint_every``
episodes and on Ctrl-C) and is renamed into place when its evaluation is written, so rerunning
the same command resumes: finished runs are kept, an interrupted learner continues from its
checkpoint.

One concept per module: the plan file (:mod:`compare.seeds.plan`), one run and its record
(:mod:`compare.seeds.cells`), the runs several at a time (:mod:`compare.seeds.pool`), the records
read back (:mod:`compare.seeds.table`), the aggregate and its page (:mod:`compare.seeds.report`);
this module runs a plan and is the ``seeds`` command.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from compare.engine.lock import locked
from compare.engine.schedule import BACKENDS  # the one scheduler's, as mfaoi-sweep's
from compare.pages.figures_cli import draw_pages
from compare.seeds.cells import cell_folder, has_result, run_cell
from compare.seeds.plan import (
    Plan,
    budget_names,
    check_learner_keys_used,
    dumps_plan,
)
from compare.seeds.pool import run_parallel
from compare.seeds.report import budget_markdown, full_budget_markdown, publish, write_aggregate
from compare.seeds.table import Table
from compare.spec import load_spec
from mfg.runs.commandline import DOCS_DIR, WORKERS, add_backend_options, add_renamed_option
from mfg.runs.config import UserInputError, flatten, read_toml
from mfg.runs.results import write_text
from rl.memory import check_evaluation_memory

PROG_SEEDS = "mfaoi-compare seeds"

MAX_WORKERS = 1024


@dataclass(frozen=True)
class Workers:
    """How the runs are spread: ``count`` at a time on ``backend`` (compare.seeds.pool); one on
    ``local`` runs them one after another in this process."""

    backend: str = "local"
    count: int = 1
    ray_address: str | None = None


def unfinished(plan: Plan, out: Path) -> list[tuple[str, int]]:
    """The plan's (method, seed) runs without a result yet."""
    return [(name, seed) for name in plan.methods for seed in plan.seeds_for(name)
            if not has_result(cell_folder(out, name, plan.episodes_for(name), seed))]


def collect(plan: Plan, out: Path, log: Callable[[str], None] = print,
            workers: Workers = Workers()) -> Table:
    """Run (or read back) every (method, seed) of the plan: one at a time here, or the
    unfinished ones on ``workers`` first."""
    if workers.backend == "ray" or workers.count > 1:
        run_parallel(plan, out, unfinished(plan, out), workers.backend, workers.count,
                     workers.ray_address, log)
    table = Table(plan, out)
    for name in plan.methods:
        for seed in plan.seeds_for(name):
            table.results.setdefault(name, {})[seed] = run_cell(plan, name, seed, out, log)
    return table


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
    p.add_argument("--budget", metavar="NAME", help="run the plan at its named budget"
                   " [budgets.NAME] (e.g. here: what ran on the development machine) instead of"
                   " its [budget]")
    p.add_argument("--train-episodes", type=int, help="every learner's training episodes"
                   " (default: the plan's)")
    p.add_argument("--eval-episodes", type=int, help="evaluation episodes (default: the plan's)")
    add_renamed_option(p, "--num-seeds", "--seeds", type=int, metavar="N",
                       help="only the plan's first N seeds")
    p.add_argument("--methods", help="comma-separated subset of the plan's methods")
    p.add_argument("--docs", nargs="?", const=DOCS_DIR, metavar="DIR",
                   help="also copy the report and its files into DIR (default"
                   f" {DOCS_DIR}) as seeds_NAME.md, seeds_NAME_*.csv|png|json, and the runs'"
                   " records (plan, results, provenance; no checkpoints) into"
                   " DIR/records/seeds_NAME, which claims and figures read as the folder")
    add_backend_options(
        p, BACKENDS, "training runs at a time, each a child process (local), or the CPUs of the"
        f" local Ray instance (ray without --ray-address). Default {WORKERS}: one run after"
        " another in this process", "local (default) or ray: one Ray task per training run"
        " (pip install -e '.[ray]')")


def paper_budget_plan(path: Path, plan: Plan, budget: str | None) -> tuple[Path, Plan] | None:
    """The same file at its ``[budget]`` (the paper's) when the run is at a named budget of
    the same task, read now so that an edit during the runs cannot break the page; else
    None."""
    if budget is None:
        return None
    full = load_spec(path).seeds_plan(PROG_SEEDS)
    same_task = (full.settings == plan.settings and full.eval_seed == plan.eval_seed
                 and full.evaluation == plan.evaluation and full.grid == plan.grid)
    return (path, full) if same_task else None


TWIN_SUFFIX = "_here"  # the reduced-budget copies of a plan before budgets were named tables


def check_plan_path(path: Path) -> None:
    """A reduced-budget twin that no longer exists (``uavs5_here.toml``) is refused with the
    spelling that replaced it (``uavs5.toml --budget here``)."""
    if path.exists() or not path.stem.endswith(TWIN_SUFFIX):
        return
    plan = path.with_name(path.stem[:-len(TWIN_SUFFIX)] + path.suffix)
    if plan.is_file() and TWIN_SUFFIX[1:] in budget_names(plan):
        raise UserInputError(f"{str(path)!r} is now the budget 'here' of {str(plan)!r}: run"
                             f" mfaoi-compare seeds {plan} --budget here")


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


def check_seeds_folder(out: Path, plan: Plan) -> None:
    """Resume only a seeds folder of the same plan (name, settings, grid, evaluation); never
    write into another kind of folder."""
    if out.exists() and not (out / "plan.toml").is_file() and any(out.iterdir()):
        raise UserInputError(f"--out {str(out)!r} is not a seeds folder: choose another")
    if (out / "plan.toml").is_file():
        old = read_toml(out / "plan.toml")
        same = (old.get("name") == plan.name and flatten(old.get("set", {})) == dict(plan.settings)
                and old.get("eval_seed") == plan.eval_seed
                and old.get("evaluation", "common") == plan.evaluation
                and old.get("grid", {}) == {k: list(v) for k, v in plan.grid}
                and old.get("budget", {}).get("eval_episodes") == plan.eval_episodes)
        if not same:
            raise UserInputError(f"--out {str(out)!r} holds plan {old.get('name')!r} with other"
                                 " settings or evaluation episodes: choose another folder")


def _point_of(full: Plan, point: Plan) -> Plan:
    """The paper-budget plan's point that matches ``point`` (the same name)."""
    return next(p for p in full.points() if p.name == point.name)


def cmd_seeds(args) -> int:
    """``mfaoi-compare seeds``: check the input, run the plan, write the report."""
    check_plan_path(Path(args.plan))
    plan = load_spec(args.plan, args.budget).seeds_plan(PROG_SEEDS)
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
    if args.num_seeds is not None and args.num_seeds > len(plan.seeds):
        raise UserInputError(f"--num-seeds = {args.num_seeds} does nothing beyond the plan's"
                             f" {len(plan.seeds)} seeds (it takes the first N): give at most"
                             f" {len(plan.seeds)}, or list more seeds in the plan")
    plan = plan.scaled(args.train_episodes, args.eval_episodes, args.num_seeds, methods)
    for point in plan.points():
        check_evaluation_memory(point.scenario(point.eval_seed), point.eval_episodes,
                                "mfaoi-compare seeds")  # before any run trains
    out = Path(args.out)
    check_seeds_folder(out, plan)
    for point in plan.points() if plan.grid else ():
        check_seeds_folder(out / point.name, point)
    options = [(f"--{k.replace('_', '-')}", v) for k, v in vars(args).items()
               if k in ("budget", "train_episodes", "eval_episodes", "num_seeds", "methods",
                        "docs", "ray_address") and v is not None]
    options += [(k, v) for k, v, default in (("--workers", args.workers, WORKERS),
                                             ("--backend", args.backend, "local"))
                if v != default]
    command = " ".join(["mfaoi-compare seeds", args.plan, "--out", args.out,
                        *(f"{k} {v}" for k, v in options)])
    workers = Workers(args.backend, args.workers, args.ray_address)
    with locked(out):  # the sweep's lock: one writer per experiment folder
        if plan.grid:  # the whole plan here, one seeds folder per point beneath
            out.mkdir(parents=True, exist_ok=True)
            write_text(out / "plan.toml", dumps_plan(plan))
        for point in plan.points():
            where = out / point.name if plan.grid else out
            full = paper_budget_plan(Path(args.plan), plan, args.budget)
            text = run_plan(point, where, command=command, workers=workers,
                            full_plan=None if full is None else (full[0], _point_of(
                                full[1], point)))
            print(short_summary(text, where / "report.md"))
            if args.docs:
                for path in publish(where, Path(args.docs), f"seeds_{point.name}"):
                    print(f"wrote {path}")
        if plan.figures:  # the spec's figures, from the folder as mfaoi-compare figures does
            draw_pages([str(out)], out, f"mfaoi-compare figures {out} --out {out}",
                       plan.figures)
    return 0
