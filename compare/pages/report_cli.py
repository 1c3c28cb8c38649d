"""``mfaoi-compare report``: run (or resume) the experiments with a budget and write Markdown
reports with PNG figures and CSV tables.

Each experiment runs through the sweep runner (``compare.engine``) into ``RUNS/NAME/``, so a
killed report resumes where it stopped and finished cells are never recomputed. Each report
page says which command and budget made it. The index page puts the paper's headline claims
beside what we measured, wherever the experiments that measure them are in the run.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import platform
import shlex
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from compare.engine import open_sweep, run_sweep
from compare.engine.runner import RunOptions, sweep_command
from compare.engine.workers import LocalWorkers
from compare.experiments import (
    Budget,
    Experiment,
    dumps_experiment,
)
from compare.pages import figures
from compare.pages.claims import claim_rows, claims_markdown, samples_from_cells
from compare.pages.figures import CellResult
from compare.records import PLAN_FILE, SWEEP_FILE, collect
from compare.seeds.table import environment_line
from compare.spec import load_spec
from mfg.runs.commandline import DOCS_DIR, WORKERS, add_renamed_option
from mfg.runs.config import UserInputError
from mfg.runs.progress import say
from mfg.runs.results import check_out_path, package_versions, read_json, write_text
from mfg.solver_config import SolverConfig
from rl.methods import LEARNERS, METHODS, SECTION_METHODS


@dataclass(frozen=True)
class Preset:
    """A ``--budget`` of the report; None keeps the experiment file's value."""

    train_episodes: int | None
    eval_episodes: int | None
    seeds: int | None  # at most the file's
    # The PDE grid (solver.n) at most this, in the experiments whose every method solves it
    # (solver.* applies to the mfg method alone): the tiny budget's n = 128 consistency solve
    # alone took minutes
    grid_n: int | None = None


PRESETS = {
    "tiny": Preset(3, 4, 1, grid_n=16),
    "small": Preset(300, 50, 2),
    "file": Preset(None, None, None),
}


PROG = "mfaoi-compare report"
REPORT = PROG  # the command named when a file given to it is a seeds plan
DEFAULT_OUT = "results/reports"  # a results folder: never the committed pages by default
DOCS_OUT = DOCS_DIR  # the committed pages, rewritten only with --docs


def report_out(args: argparse.Namespace) -> Path:
    """Where the pages go: --out (default results/reports), or docs/reports with --docs; an
    --out into docs/reports without --docs is refused (it would rewrite committed pages)."""
    docs = Path(DOCS_OUT).resolve()
    if args.docs:
        if args.docs.endswith(".toml"):  # --docs takes an optional folder: not a file
            raise UserInputError(f"--docs {args.docs!r} takes a folder: put the experiment"
                                 " files before --docs")
        if args.out is not None and Path(args.out).resolve() != Path(args.docs).resolve():
            raise UserInputError(f"--docs writes into {args.docs}/: drop --out {args.out!r}")
        return Path(args.docs)
    out = check_out_path(args.out if args.out is not None else DEFAULT_OUT)  # not ., ~, /
    if out.resolve().is_relative_to(docs):
        raise UserInputError(f"--out {str(out)!r} is inside the committed {DOCS_OUT}/: pass"
                             " --docs to regenerate those pages, or choose another folder")
    return out


def add_report_parser(sub) -> None:
    """The ``report`` subcommand and its options."""
    p = sub.add_parser("report", help="run the experiments and write Markdown reports",
                       description=__doc__.split("\n\n")[0].replace("\n", " "))
    p.add_argument("experiments", nargs="*", metavar="EXPERIMENT.toml",
                   help="experiment files (default: every experiments/*.toml)")
    p.add_argument("--budget", choices=tuple(PRESETS), default="small",
                   help="tiny (CI: 3 training and 4 evaluation episodes, one seed, the PDE on a"
                        " 16 x 16 grid where only the mfg method runs), small"
                        " (default: 300 and 50, two seeds), or file (each file's own budget)")
    p.add_argument("--train-episodes", type=int, help="override the preset")
    p.add_argument("--eval-episodes", type=int, help="override the preset")
    add_renamed_option(p, "--num-seeds", "--seeds", type=int, metavar="N",
                       help="use the first N seeds of each file (default: the budget's, at"
                            " most the file's)")
    p.add_argument("--methods", metavar="M,M,...",
                   help="run only these of each file's methods (e.g. rstd,mfhppo)")
    p.add_argument("--no-run", action="store_true",
                   help="run nothing: write the pages from the cells already finished")
    p.add_argument("--workers", type=int, default=WORKERS, metavar="N",
                   help=f"cells at a time, each on a worker process that runs cell after cell"
                        f" (default {WORKERS})")
    p.add_argument("--runs", default="runs", metavar="DIR",
                   help="where the cells' results live (resumable; default runs/)")
    p.add_argument("--out", default=None, metavar="DIR",
                   help=f"where the Markdown, PNG and CSV files go (default {DEFAULT_OUT});"
                        f" the committed pages in {DOCS_OUT}/ only with --docs")
    p.add_argument("--docs", nargs="?", const=DOCS_OUT, default=None, metavar="DIR",
                   help=f"regenerate the committed pages: write into DIR (default {DOCS_OUT}/)"
                        " instead of --out")


def requested(args: argparse.Namespace, exp: Experiment) -> Experiment:
    """The experiment as this report runs it: budget preset, seeds and method filter applied."""
    budget, seeds = resolve_budget(args, exp)
    methods = exp.methods
    if args.methods:
        wanted = [m.strip() for m in args.methods.split(",")]
        unknown = [m for m in wanted if m not in METHODS]
        if unknown:
            raise UserInputError(f"--methods: {unknown[0]!r} is not a method: expected some of"
                                 f" {', '.join(METHODS)}")
        methods = tuple(m for m in exp.methods if m in wanted)
    return dataclasses.replace(exp, budget=budget, seeds=seeds, methods=methods,
                               settings=coarse_settings(exp, methods, PRESETS[args.budget]))


def coarse_settings(exp: Experiment, methods: tuple[str, ...], preset: Preset
                    ) -> tuple[tuple[str, Any], ...]:
    """The experiment's settings with the preset's grid: ``solver.n`` at most
    ``preset.grid_n`` where every method runs the solver (elsewhere, and without a
    ``grid_n``, the file's settings unchanged)."""
    solvers = SECTION_METHODS["solver"]
    if preset.grid_n is None or not methods or any(m not in solvers for m in methods):
        return exp.settings
    settings = dict(exp.settings)
    n = int(settings.get("solver.n", SolverConfig().n))  # 0: the solver's automatic grid
    n = preset.grid_n if n == 0 else min(n, preset.grid_n)
    return tuple(sorted((settings | {"solver.n": n}).items()))


def check_report_args(args: argparse.Namespace) -> None:
    """Refuse counts out of range (one-line error naming the option and the range)."""
    for name, v, lo in (("--train-episodes", args.train_episodes, 1),
                        ("--eval-episodes", args.eval_episodes, 2),
                        ("--num-seeds", args.num_seeds, 1),
                        ("--workers", args.workers, 1)):
        if v is not None and v < lo:
            raise UserInputError(f"{name} = {v} is out of range: allowed [{lo}, inf]")


def resolve_budget(args: argparse.Namespace, exp: Experiment) -> tuple[Budget, tuple[int, ...]]:
    """The budget and seeds this report runs an experiment with: the preset, then the explicit
    overrides; the preset's seeds at most the file's, an explicit ``--seeds N`` beyond the
    file's refused."""
    preset = PRESETS[args.budget]
    train, evaluate, seeds = preset.train_episodes, preset.eval_episodes, preset.seeds
    train = args.train_episodes if args.train_episodes is not None else train
    evaluate = args.eval_episodes if args.eval_episodes is not None else evaluate
    if args.num_seeds is None:
        # The preset's seed count is a ceiling, not a demand: a file that lists fewer seeds
        # (experiments/consistency.toml lists one) runs all of its own.
        n_seeds = min(seeds or len(exp.seeds), len(exp.seeds))
    else:
        n_seeds = args.num_seeds
    if n_seeds > len(exp.seeds):
        raise UserInputError(f"--num-seeds = {n_seeds} is out of range for {exp.name}: its file"
                             f" lists {len(exp.seeds)} seeds, allowed [1, {len(exp.seeds)}]")
    return exp.budget.scaled(train, evaluate), exp.seeds[:n_seeds]


def run_cells(exp: Experiment, runs: Path, workers: int, local: LocalWorkers | None = None,
              ) -> None:
    """Run the experiment's missing cells through the sweep runner (finished ones are kept);
    a cell that fails is recorded by the sweep and left out of the page."""
    folder = runs / exp.name
    runs.mkdir(parents=True, exist_ok=True)
    # The experiment exactly as this report asks for it; kept in the sweep folder afterwards.
    spec = runs / f".{exp.name}.requested.toml"
    write_text(spec, dumps_experiment(exp))
    options = RunOptions(workers=workers)
    try:
        sweep = open_sweep(spec, folder)  # refuses a folder that is not this experiment's sweep
    except BaseException:
        spec.unlink(missing_ok=True)  # and then nothing of ours is left, in it or beside it
        raise
    try:
        run_sweep(sweep, options, sweep_command(spec, folder, options), local)
    finally:
        if folder.is_dir():  # the sweep's own folder now: keep how it was asked for
            os.replace(spec, folder / "requested.toml")
        else:
            spec.unlink(missing_ok=True)


def report_page(exp: Experiment, rows: list[CellResult], command: str, out: Path,
                folder: Path | None = None) -> str:
    """One experiment's Markdown page: what made it (command, budget, cells finished, and with
    the sweep ``folder`` the machine and the cells' wall time) and its figure and table."""
    body = figures.RENDERERS[exp.figure](exp, rows, out)
    budget, seeds = exp.budget, exp.seeds
    expected = len(exp.methods) * len(seeds) * max(1, _grid_size(exp))
    return (f"# {exp.title}\n\nExperiment `experiments/{exp.name}.toml`, made by\n\n"
            f"    {command}\n\n"
            f"Budget: {budget.train_episodes} training episodes per learner,"
            f" {budget.eval_episodes} seeded evaluation episodes per run, seeds"
            f" {', '.join(map(str, seeds))}; {len(rows)} of {expected} cells finished.\n\n"
            + (machine_markdown(folder) if folder is not None else "")
            + f"{body}\n")


def machine_markdown(folder: Path) -> str:
    """The machine this page was written on and the wall time its cells took (their sum, from
    the sweep's ``results.json``; cells that ran elsewhere count as they ran)."""
    rows = []
    if (folder / "results.json").is_file():
        rows = read_json(folder / "results.json", "sweep results").get("rows", [])
    wall = sum(float(r.get("wall_time_s") or 0.0) for r in rows if r.get("status") == "done")
    return (f"Machine: {environment_line()}; the cells took {wall / 60:.1f} min of wall time,"
            " summed.\n\n")


def _grid_size(exp: Experiment) -> int:
    size = 1
    for _, vals in exp.grid:
        size *= len(vals)
    return size


def cmd_report(args: argparse.Namespace) -> int:
    """``report``: run (or resume, or with --no-run only re-read) every experiment, write one
    page each and the index."""
    paths = [Path(p) for p in args.experiments] or sorted(Path("experiments").glob("*.toml"))
    if not paths:
        raise UserInputError("no experiment files given and none in experiments/")
    check_report_args(args)
    refuse_run_folders(paths)
    out, runs = report_out(args), Path(args.runs)
    # all checked before any run; one reader for every experiment file (compare.spec)
    exps = [requested(args, load_spec(p).grid_file(REPORT)) for p in paths]
    out.mkdir(parents=True, exist_ok=True)
    command = shlex.join(["mfaoi-compare", "report", *map(str, args.experiments),
                          "--budget", args.budget, *_flags(args),
                          *(["--docs"] if args.docs == DOCS_OUT else
                            ["--docs", args.docs] if args.docs else []),
                          *(["--no-run"] if args.no_run else [])])
    with LocalWorkers() as local:  # every experiment's cells on the same workers
        results = run_and_draw(args, exps, runs, out, command, local)
    say(PROG, "writing the index: the paper's claims over every experiment run so far")
    write_text(out / "README.md", index_page(all_results(runs, results), command, out))
    say(PROG, f"wrote {out / 'README.md'}")
    return 0


def run_and_draw(args: argparse.Namespace, exps: list[Experiment], runs: Path, out: Path,
                 command: str, local: LocalWorkers) -> dict:
    """Run (unless --no-run) and draw each experiment's page; {name: (experiment, cells)}."""
    results: dict[str, tuple[Experiment, list[CellResult]]] = {}
    for exp in exps:
        folder = runs / exp.name
        if args.no_run and (folder / "requested.toml").is_file():
            # Re-render what was run, as it was asked for and by the command that ran it.
            exp = load_spec(folder / "requested.toml").grid_file(REPORT)
            made_by = _read_or(folder / "command.txt", command)
        else:
            if not args.no_run:
                run_cells(exp, runs, args.workers, local)
                write_text(folder / "command.txt", command + "\n")
            made_by = command
        rows = collect(exp, folder)
        # drawing a page only reads the cells' records, but the density page's exact W1 per
        # slot (one transport problem each) can take a while
        say(PROG, f"drawing {exp.name} from {len(rows)} finished cells")
        page = report_page(exp, rows, made_by, out, folder)
        write_text(out / f"{exp.name}.md", page)
        results[exp.name] = (exp, rows)
        say(PROG, f"wrote {out / (exp.name + '.md')}")
    return results


def refuse_run_folders(paths: list[Path]) -> None:
    """A folder that already holds runs is not an experiment file: name the commands that draw
    it (one line, exit 2) rather than fail to read it as TOML."""
    for path in paths:
        if (path / PLAN_FILE).is_file():
            raise UserInputError(f"{str(path)!r} is a folder of mfaoi-compare seeds, not an"
                                 f" experiment file: draw it with mfaoi-compare figures {path}"
                                 f" or mfaoi-compare claims {path}")
        if (path / SWEEP_FILE).is_file():
            raise UserInputError(f"{str(path)!r} is a sweep folder, not an experiment file:"
                                 f" draw it with mfaoi-compare figures {path} or mfaoi-compare"
                                 f" claims {path}")


def all_results(runs: Path, fresh: dict) -> dict:
    """This invocation's experiments, then every other one already run into ``runs`` (so the
    index covers reports made by earlier invocations too)."""
    out = dict(fresh)
    for spec in sorted(runs.glob("*/requested.toml")):
        exp = load_spec(spec).grid_file(REPORT)
        if exp.name not in out:
            out[exp.name] = (exp, collect(exp, spec.parent))
    return out


def _read_or(path: Path, default: str) -> str:
    return path.read_text().strip() if path.is_file() else default


def _flags(args: argparse.Namespace) -> list[str]:
    flags = []
    for name in ("train_episodes", "eval_episodes", "num_seeds", "methods", "workers", "runs",
                 "out"):
        v = getattr(args, name)
        if v is not None:
            flags += [f"--{name.replace('_', '-')}", str(v)]
    return flags


def other_pages(out: Path, report_pages: set[str]) -> list[tuple[str, str]]:
    """(name, title) of the pages in ``out`` that the report did not write (other commands'
    pages, so that regenerating the index keeps their links), by their first heading."""
    pages = []
    for path in sorted(out.glob("*.md")):
        name = path.stem
        if name in report_pages or name in ("README", "discussion"):
            continue
        first = path.read_text(encoding="utf-8").lstrip().splitlines()[:1]
        title = first[0].lstrip("# ").strip() if first and first[0].startswith("#") else name
        pages.append((name, title))
    return pages


def index_page(results: dict, command: str, out: Path | None = None) -> str:
    """The index: a link per report, the learners' budgets, where the code and machine came from,
    and the paper's claims beside ours."""
    lines = [f"- [{exp.title}]({name}.md)" for name, (exp, _) in sorted(results.items())]
    trained = sorted({exp.budget.train_episodes for exp, rows in results.values()
                      if any(r.method in LEARNERS for r in rows)})
    if trained:
        lines.append(f"\nLearners here trained for {', '.join(map(str, trained))} episodes;"
                     " the paper trains for 3000. Below that budget a learner's numbers say how"
                     " far it got, not what the method can do.")
    others = other_pages(out, set(results)) if out is not None else []
    if others:
        lines.append("\nWritten by other commands (`mfaoi-compare seeds`, `certify`, benchmarks;"
                     " each page names its own command and budget):\n")
        lines += [f"- [{title}]({name}.md)" for name, title in others]
    if out is not None and (out / "discussion.md").is_file():
        lines.append("\nWhat these numbers mean, and where we disagree with the paper:"
                     " [discussion](discussion.md).")
    versions = package_versions()
    return ("# Reports\n\nEach page names the command and budget that made it. This index was"
            " last written by\n\n    " + command + "\n\nfrom commit "
            + f"{versions['mfaoi_commit']} on {platform.machine()} ({os.cpu_count()} CPUs), Python"
            f" {versions['python']}, torch {versions['torch']}, numpy {versions['numpy']}.\n\n"
            + "\n".join(lines) + "\n\n"
            + claims_markdown(claim_rows(samples_from_cells(results)),
                              heading="## The paper's claims in these runs") + "\n")
