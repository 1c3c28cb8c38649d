"""``mfaoi-compare figures DIR ...``: the paper's Fig. 3a, 3b and 4 over training seeds
(:mod:`compare.pages.seed_figures`) drawn from experiment folders of either kind
(:mod:`compare.records`: seeds folders and sweeps), printed and optionally written as each
figure's ``.md``, ``.png`` and ``.csv``."""

from __future__ import annotations

import sys
from collections.abc import Sequence
from pathlib import Path

from compare.pages.claims import samples_from_cells
from compare.pages.claims_cli import read_sources, sweep_line
from compare.pages.seed_figures import FIG4, SWEEPS, Page, sweep_page, training_page
from compare.seeds.plan import FIGURES as PLAN_FIGURES
from compare.seeds.table import samples
from mfg.runs.commandline import DOCS_DIR
from mfg.runs.config import UserInputError
from mfg.runs.results import check_out_path, is_ours, write_marker, write_text


def add_figures_parser(sub) -> None:
    """Add ``mfaoi-compare figures`` to the subcommands."""
    p = sub.add_parser("figures", help="the paper's Fig. 3a, 3b and 4 over training seeds from"
                       " seeds folders or sweeps at several scenarios (IQM and bootstrap CIs)",
                       description="Draw the paper's Fig. 3a (AoI against I), 3b (against J)"
                       " and 4 (training curves) over training seeds from mfaoi-compare seeds"
                       " folders (and sweeps of mfaoi-sweep or mfaoi-compare report) that differ"
                       " only in the swept setting: the IQM per method with"
                       " its stratified-bootstrap 95% CI and median/IQR/min-max bands.")
    p.add_argument("folders", nargs="+", metavar="DIR",
                   help="folders written by mfaoi-compare seeds (one scenario each), mfaoi-sweep"
                        " or mfaoi-compare report (read only)")
    p.add_argument("--out", metavar="DIR", help="write DIR/seeds_fig3a_uavs.md|png|csv,"
                   " DIR/seeds_fig3b_sensors.* and DIR/seeds_fig4_training.* (those drawn)")
    p.add_argument("--docs", nargs="?", const=DOCS_DIR, metavar="DIR",
                   help=f"the same files into DIR (default {DOCS_DIR}): the committed pages")


def cmd_figures(args) -> int:
    """``mfaoi-compare figures``: read every folder, then print (and write) each figure's page,
    or the line saying why it is not drawn."""
    if args.out and args.docs:
        raise UserInputError(f"--out {args.out!r} and --docs {args.docs!r}: give one of them")
    command = " ".join(["mfaoi-compare figures", *args.folders]
                       + (["--docs", args.docs] if args.docs else [])
                       + (["--out", args.out] if args.out and not args.docs else []))
    target = args.docs or args.out
    own = bool(args.out and not args.docs)  # --out: a results folder of this tool
    if own:
        check_pages_folder(Path(args.out))
    pages = draw_pages(args.folders, Path(target) if target else None, command, mark=own)
    if target is None and pages:
        print("mfaoi-compare figures: printed the pages only, no PNG written: pass --out DIR"
              f" to write each figure's .md, .png and .csv (--docs: into {DOCS_DIR})",
              file=sys.stderr)
    return 0


def check_pages_folder(out: Path) -> None:
    """``--out`` for the pages, checked before any work: a folder this tool wrote (its
    marker: a later run writes its pages again there) or a new one; an existing one that this
    tool did not write is refused where it holds a file a page would replace (a folder of your
    own stays yours), and so is anything but a folder."""
    check_out_path(out)
    if out.is_symlink() or (out.exists() and not out.is_dir()):
        raise UserInputError(f"--out {str(out)!r} is not a folder: choose another one")
    if not out.exists() or is_ours(out):
        return
    names = [f"{name}{ext}" for name in FIGURES.values() for ext in (".md", ".png", ".csv")]
    clash = next((n for n in names if (out / n).exists()), None)
    if clash is not None:
        raise UserInputError(f"--out {str(out)!r} holds {clash}, which this tool did not write"
                             " (the folder has no results marker): choose another folder")


# the pages of the figures a plan may ask for (``figures = ["fig3a"]``, seed_plan.FIGURES)
FIGURES = dict(zip(PLAN_FIGURES, (SWEEPS[0].name, SWEEPS[1].name, FIG4), strict=True))


def draw_pages(folders: Sequence[str], docs: Path | None, command: str,
               only: Sequence[str] | None = None, mark: bool = False) -> list[Page]:
    """Read every folder, then print (and write into ``docs``) each figure's page (those of
    ``only``, keys of :data:`FIGURES`, when given), or the line saying why it is not drawn;
    returns the pages drawn. ``mark``: a ``docs`` folder made here gets the marker of a
    results folder this tool wrote."""
    seeds, sweeps = read_sources(folders, str(docs) if docs else None)
    tables = {str(t.out): t for t in seeds}
    found, lines = [s for t in seeds for s in samples(t)], {}
    for sweep in sweeps:  # a sweep folder: its cells' samples, each source named by one line
        made = samples_from_cells({str(sweep.folder): (sweep.experiment, sweep.cells)})
        found += made
        lines |= dict.fromkeys((m.source for m in made), sweep_line(sweep))
    wanted = {FIGURES[f] for f in only} if only is not None else set(FIGURES.values())
    pages = []
    for name, make in [*((s.name, lambda s=s: sweep_page(s, found)) for s in SWEEPS),
                       (FIG4, lambda: training_page(found))]:
        if name not in wanted:
            continue
        page = make()
        if isinstance(page, str):
            print(page)
        else:
            pages.append(page)
    for page in pages:
        text = page.text(command, tables, figure=docs is not None, sweeps=lines)
        print("\n" + text)
        if docs is not None:
            if mark and not docs.exists():
                docs.mkdir(parents=True)
                write_marker(docs, argv=sys.argv)
            docs.mkdir(parents=True, exist_ok=True)
            page.draw(docs / f"{page.name}.png")
            write_text(docs / f"{page.name}.md", text)
            write_text(docs / f"{page.name}.csv", page.table)
            print(f"wrote {docs / page.name}.md, .png, .csv")
    return pages
