"""``mfaoi-compare claims DIR ...``: every claim of the paper (:mod:`compare.pages.claims`) tested
over the records of one or more experiment folders (multi-seed folders and sweeps,
:mod:`compare.records`), printed and optionally written into the docs as ``claims.md`` and
``claims.csv``. (The training time on the page is the seeds folders'.)
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

from compare.pages.claims import claim_rows, claims_csv, claims_markdown, samples_from_cells
from compare.records import SweepRecords, folder_kind, read_sweep
from compare.seeds.table import (
    Table,
    code_line,
    environment_line,
    read_tables,
    run_seconds,
    samples,
)
from mfg.runs.commandline import DOCS_DIR
from mfg.runs.config import UserInputError
from mfg.runs.results import write_text


def add_claims_parser(sub) -> None:
    """Add ``mfaoi-compare claims`` to the subcommands."""
    p = sub.add_parser("claims", help="every claim of the paper tested over the runs of one or"
                       " more experiment folders, with a verdict and a CI each",
                       description="Test every claim of the paper over the runs of one or more"
                       " experiment folders (mfaoi-compare seeds folders, and sweeps of"
                       " mfaoi-sweep or mfaoi-compare report), each at the scenario the paper"
                       " makes it: the reduction with a stratified-bootstrap CI and a verdict.")
    p.add_argument("folders", nargs="+", metavar="DIR",
                   help="folders written by mfaoi-compare seeds, mfaoi-sweep or mfaoi-compare"
                        " report (read only)")
    p.add_argument("--docs", nargs="?", const=DOCS_DIR, metavar="DIR",
                   help=f"also write DIR/claims.md and DIR/claims.csv (default DIR: {DOCS_DIR})")


def source_line(table: Table) -> str:
    """``- `DIR`: title (settings); `method` episodes × seeds, ...`` for one seeds folder."""
    plan = table.plan
    settings = ", ".join(f"{k} = {v}" for k, v in plan.settings)
    budgets = ", ".join(f"`{m}` {plan.episodes_for(m)} × {len(table.results[m])}"
                        for m in plan.methods if m in table.results)
    own = "; run k evaluated on seed k's episodes" if plan.evaluation == "per_seed" else ""
    return f"- `{table.out}`: {plan.title} ({settings}); {budgets}{own}"


def _unique(folders: Sequence[str], docs: str | None) -> list[str]:
    """The folders, each once (a folder named twice is read once); refuses a ``--docs`` that
    is a file."""
    if docs and Path(docs).exists() and not Path(docs).is_dir():
        raise UserInputError(f"--docs {docs!r} is a file, not a folder")
    unique: dict[Path, str] = {}
    for f in folders:
        unique.setdefault(Path(f).resolve(), f)
    return list(unique.values())


def read_sources(folders: Sequence[str], docs: str | None
                 ) -> tuple[list[Table], list[SweepRecords]]:
    """Every experiment folder read and checked before anything is written: the seeds folders
    and the sweeps (:mod:`compare.records`)."""
    tables, sweeps = [], []
    for f in _unique(folders, docs):
        if folder_kind(Path(f)) == "seeds":
            tables += read_tables(Path(f))
        else:
            sweeps.append(read_sweep(Path(f)))
    return tables, sweeps


def sweep_line(sweep: SweepRecords) -> str:
    """``- `DIR`: title (a sweep: cells, seeds, budget)`` for one sweep folder."""
    exp = sweep.experiment
    return (f"- `{sweep.folder}`: {exp.title} (a sweep: {len(sweep.cells)} finished cells,"
            f" seeds {', '.join(map(str, exp.seeds))}, {exp.budget.train_episodes} training"
            f" episodes per learner, each cell evaluated on its own seed's"
            f" {exp.budget.eval_episodes} episodes)")


def cmd_claims(args) -> int:
    """``mfaoi-compare claims``: read the folders, test the claims, print (and write) them."""
    tables, sweeps = read_sources(args.folders, args.docs)
    found = [s for t in tables for s in samples(t)] + samples_from_cells(
        {str(s.folder): (s.experiment, s.cells) for s in sweeps})
    rows = claim_rows(found)
    command = " ".join(["mfaoi-compare claims", *args.folders]
                       + (["--docs", args.docs] if args.docs else []))
    train_s = sum(run_seconds(t.out, m, r) for t in tables for m, runs in t.results.items()
                  for r in runs.values())
    source_lines = [source_line(t) for t in tables] + [sweep_line(s) for s in sweeps]
    kinds = "`mfaoi-compare seeds`" + (" and the sweeps" if sweeps else "")
    text = ("# The paper's claims, tested over seeds\n\n"
            f"Made by `{command}` from the folders of {kinds} below (training"
            " episodes × training seeds per method; each folder's own page names the command"
            " that ran it). The paper trains for 3000 episodes.\n\n" + "\n".join(source_lines)
            + f"\n\nMachine: {environment_line()}. Training took {train_s / 60:.1f} min of"
            f" wall time in all, summed over the runs. {code_line(tables)}\n\n"
            + claims_markdown(rows, heading="## Claims"))
    print(text)
    if args.docs:
        docs = Path(args.docs)
        docs.mkdir(parents=True, exist_ok=True)
        write_text(docs / "claims.md", text)
        write_text(docs / "claims.csv", claims_csv(rows))
        print(f"wrote {docs / 'claims.md'}, {docs / 'claims.csv'}")
    return 0

