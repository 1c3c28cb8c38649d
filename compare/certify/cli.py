"""``mfaoi-compare certify``: the grid of :mod:`compare.certify.certificates` as a resumable
results folder, its cells on the experiment engine (:mod:`compare.certify.grid`: ``--workers N``
child processes, or ``--backend ray``).

    mfaoi-compare certify --solution results/mfg --out results/certify
    mfaoi-compare certify --solution results/mfg --out results/certify --resume   # after Ctrl-C
    mfaoi-compare certify --solution results/mfg --out results/quick --budget quick  # a minute
    mfaoi-compare certify --solution results/mfg --out results/certify --workers 2

The base scenario is the solution's (its ``config.toml``); every cell changes only the swarm
size and the sensor layout (``certify.sizes``, ``certify.layouts``) and is solved again with
the solution's solver settings (the given solution serves its own cell). ``--set`` takes
``certify.*`` (:class:`compare.certify.certificates.CertifyConfig`), ``ppo.*`` (the best-response
learner's :class:`rl.train_config.PPOConfig`) and ``seed``; a scenario or solver value that
differs from the solution's is refused, as for ``evaluate-mfg``.

While it runs it works in ``.<out>.certify/`` beside ``--out`` (resolved config, seed,
versions, ``run.json``, one ``cells/<layout>_I<size>.json`` per finished cell, each cell's
output in ``logs/``); Ctrl-C keeps the finished cells and ``--resume`` continues from them;
when every cell is done the page (``certify.md``), the figure (``certify.png``), the table
(``certify.csv``) and ``summary.json`` are written and the folder becomes ``--out``.
"""

from __future__ import annotations

import argparse
import os
import platform
import shlex
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from compare.certify.cells import OWN_SECTIONS, resolve
from compare.certify.certificates import (
    CERTIFY_BUDGETS,
    CertifyConfig,
    best_deviation,
    ci_text,
    slope_text,
    summarise,
)
from compare.certify.grid import run_grid
from compare.engine.schedule import BACKENDS
from compare.evaluation.evaluate_cli import SOLUTION_SEED_HELP
from mfg.polling_models import DEFAULT_POLLING, UNRECORDED_POLLING, polling_model
from mfg.runs.commandline import (
    WORKERS,
    add_backend_options,
    add_output_options,
    add_set_option,
    keys_epilog,
)
from mfg.runs.config import UserInputError, to_mapping
from mfg.runs.results import (
    check_not_input,
    check_out_dir,
    install_folder,
    out_lock,
    read_json,
    remove_results_folder,
    write_json,
    write_provenance,
    write_text,
)
from rl.train_config import PPOConfig


def add_certify_parser(sub) -> None:
    """The certify subcommand's options on mfaoi-compare's subparsers."""
    p = sub.add_parser(
        "certify", help="epsilon-Nash certificates of the MFG policy for finite swarms (one UAV"
        " deviates)",
        description="For each swarm size I and layout, I - 1 UAVs fly the MFG policy of the"
        " solution and one deviates (hand-designed deviations and a learned best response):"
        " its gain in average AoI with a 95% CI, and the slope of the gain against I"
        " (certify.md|csv|png, summary.json). Resumable: finished cells are kept.",
        epilog=keys_epilog(("Certify", CertifyConfig, "certify"))
        + "\n\nThe best-response learner takes the ppo.KEY settings train-rl --help lists.",
        formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--solution", metavar="DIR",  # required, except with --resume
                   help="a solve-mfg results folder: the base scenario and its solver")
    p.add_argument("--budget", choices=tuple(CERTIFY_BUDGETS), default=None,
                   help="full (the default: certify.* as --help lists them) or quick (sizes"
                        " 5,10,30, the uniform layout, hand-designed deviations only, 20"
                        " episodes: about a minute); --config and --set win over it")
    p.add_argument("--config", metavar="FILE", help="TOML with [certify] and [ppo] tables (and"
                                                    " seed); --set wins over it")
    add_set_option(p, "certify.KEY, ppo.KEY (the best-response learner) or seed; a value of"
                      " the solution's model is refused (repeatable)")
    add_output_options(p, SOLUTION_SEED_HELP)
    p.add_argument("--resume", action="store_true",
                   help="continue an interrupted run of --out from its finished cells")
    add_backend_options(p, BACKENDS, "cells at a time, each a child process (local), or the"
                        " CPUs of the local Ray instance (ray without --ray-address). Default"
                        f" {WORKERS}: one cell after another", "local (default) or ray: one Ray"
                        " task per cell (pip install -e '.[ray]')")


def work_dir(out: Path) -> Path:
    """Where a run of ``out`` works until it is finished: ``.<out>.certify`` beside it."""
    return out.parent / f".{out.name}.certify"


def config_pairs(path: str | None) -> list[str]:
    """A --config file as --set pairs (its [certify] and [ppo] tables, and seed)."""
    if path is None:
        return []
    from mfg.runs.config import flatten, read_toml

    data = read_toml(path)
    stray = [k for k in data if k not in (*OWN_SECTIONS, "seed")]
    if stray:
        raise UserInputError(f"config file {path!r}: {stray[0]!r} is not a certify setting:"
                             " expected [certify], [ppo] tables and seed (the scenario is the"
                             " solution's)")
    return [f"{k}={v}" for k, v in flatten(data).items()]


def cmd_certify(args: argparse.Namespace) -> int:
    """Run (or resume) the certify grid and write its results folder (module doc)."""
    out = Path(args.out)
    work = work_dir(out)
    if args.workers < 1:
        raise UserInputError(f"--workers = {args.workers} is out of range: allowed [1, inf]")
    if args.solution is None and not args.resume:
        raise UserInputError("--solution DIR is required (the solve-mfg folder to certify),"
                             " except with --resume, which reads it from the run")
    if args.resume:
        if out.exists():
            raise UserInputError(f"--out {str(out)!r} already holds a finished run: nothing to"
                                 " resume")
        run = read_json(work / "run.json", "run file", ("solution", "overrides", "seed"))
        if args.overrides or args.seed is not None or args.config or args.budget:
            raise UserInputError("--resume continues with the run's own settings: drop"
                                 " --budget, --config, --set and --seed")
        args.solution = run["solution"]
        pairs, seed, budget = run["overrides"], run["seed"], run.get("budget", "full")
        check_not_input(out, {"--solution": args.solution})
    else:
        check_out_dir(out, args.overwrite, {"--solution": args.solution})
        if work.exists() and not args.overwrite:
            raise UserInputError(f"an interrupted certify of --out {str(out)!r} exists: continue"
                                 " it with --resume or start again with --overwrite")
        pairs, seed = config_pairs(args.config) + list(args.overrides), args.seed
        budget = args.budget or "full"
    resolved = resolve(args.solution, pairs, seed, budget)
    scenario, cfg, learner = resolved.scenario, resolved.certify, resolved.learner
    with out_lock(out):
        if not args.resume:
            remove_results_folder(work)  # only a folder this tool wrote
            write_provenance(work, resolved.settings(), scenario.seed)
            write_json(work / "run.json", {"solution": str(Path(args.solution).resolve()),
                                           "overrides": pairs, "seed": scenario.seed,
                                           "budget": budget,
                                           "started_unix": time.time(),
                                           "load_start": os.getloadavg()[0]})
        try:
            cells = run_grid(work, cfg, args.backend, args.workers, args.ray_address,
                             print if not args.no_progress else lambda _line: None)
        except KeyboardInterrupt:
            print(f"certify: the finished cells are kept in {str(work)!r}; continue with"
                  f" mfaoi-compare certify --out {shlex.quote(str(out))} --resume",
                  file=sys.stderr)
            raise
        run = read_json(work / "run.json", "run file")
        run.update(wall_time_s=time.time() - run["started_unix"], load_end=os.getloadavg()[0])
        summary = summarise(cells, cfg.layout_list())
        write_outputs(work, cells, summary, cfg, learner, scenario, run)
        install_folder(work, out, overwrite=args.overwrite, finishes=True)
    for layout, s in summary.items():
        print(f"{layout}: slope of the best deviation's own gain against I"
              f" {slope_text(s['fits']['best_own'])}")
    print(f"results in {args.out}")
    return 0


# ----- outputs ---------------------------------------------------------------------------
def table_rows(cells: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """One row per (layout, I, deviation) with its gains, the best one marked."""
    rows = []
    for c in sorted(cells, key=lambda c: (c["layout"], c["num_uavs"])):
        best_name, _, _ = best_deviation(c)
        for name, g in [*c["hand"].items(),
                        *([("learned", c["learned_mean"])] if c["learned_mean"] else [])]:
            rows.append({"layout": c["layout"], "num_uavs": c["num_uavs"], "deviation": name,
                         "own_gain": g["own_gain"], "own_gain_ci95": g["own_gain_ci95"],
                         "swarm_gain": g["swarm_gain"], "swarm_gain_ci95": g["swarm_gain_ci95"],
                         "best": name == best_name,
                         "undeviated_swarm_aoi": c["undeviated_swarm_aoi"],
                         "undeviated_own_cost": c["undeviated_own_cost"]})
    return rows


def write_outputs(folder: Path, cells, summary, cfg: CertifyConfig, learner: PPOConfig,
                  scenario, run: dict[str, Any]) -> None:
    """certify.csv, summary.json, certify.png and certify.md into ``folder``."""
    rows = table_rows(cells)
    keys = list(rows[0]) if rows else []
    write_text(folder / "certify.csv", ",".join(keys) + "\n" + "".join(
        ",".join(f"{r[k]:.6g}" if isinstance(r[k], float) else str(r[k]) for k in keys) + "\n"
        for r in rows))
    wall = run["wall_time_s"]  # since the first start (a resumed run's pauses included)
    write_json(folder / "summary.json", {"layouts": summary, "cells": cells,
                                         "wall_time_s": wall, "load_start": run["load_start"],
                                         "load_end": run["load_end"]})
    plot_gains(folder / "certify.png", cells, summary)
    write_text(folder / "certify.md", report_page(cells, summary, cfg, learner, scenario, run,
                                                  wall))


def _best_gains(rows, key: str) -> tuple[np.ndarray, np.ndarray]:
    """The best deviation's signed gains ``key`` and their CI half-widths, one per cell."""
    vals = [(c["hand"][b[0]] if b[0] != "learned" else c["learned_mean"])
            for c, b in zip(rows, (best_deviation(c) for c in rows), strict=True)]
    return (np.array([v[key] for v in vals], dtype=float),
            np.array([v[key + "_ci95"] for v in vals], dtype=float))


def _symlog_ticks(ax, linthresh: float) -> None:
    """0 and the decades beyond the linear band, on both sides as far as the data go (the
    default locator also ticks decades inside the band, where their labels overlap)."""
    from matplotlib.ticker import FixedLocator, LogFormatterSciNotation, NullLocator

    lo, hi = ax.get_ylim()
    first = int(np.ceil(np.log10(linthresh)))
    ticks = [0.0]
    for sign, end in ((1.0, hi), (-1.0, -lo)):
        k = first
        while end > 0 and 10.0 ** k <= end * 1.0001:
            ticks.append(sign * 10.0 ** k)
            k += 1
    ax.yaxis.set_major_locator(FixedLocator(sorted(ticks)))
    ax.yaxis.set_major_formatter(LogFormatterSciNotation(linthresh=linthresh))
    ax.yaxis.set_minor_locator(NullLocator())


def plot_gains(path: Path, cells, summary) -> None:
    """``certify.png``: :func:`gains_figure`."""
    from mfg.plots import save_figure

    save_figure(gains_figure(cells, summary), path)


def gains_figure(cells, summary):
    """The best deviation's (and the learned one's) signed gains against I with their 95%
    CIs, and the log-log fits. The y axis is symmetric-log: logarithmic beyond the smallest
    CI half-width, linear within it, so a deviation that loses sits below 0 and a CI through
    0 crosses the zero line instead of running off a log axis."""
    from compare.plots import LEGEND_SIZE, PANEL_TITLE_SIZE
    from mfg.plots import plain_log_ticks, subplots

    fig, axes = subplots(1, 2, figsize=(12, 5.4), constrained_layout=True)
    markers = dict(zip(summary, "os^vD", strict=False))
    colours = dict(zip(summary, ("C0", "C3", "C2", "C4", "C1"), strict=False))
    sizes_all: set[int] = set()
    for ax, key in ((axes[0], "own_gain"), (axes[1], "swarm_gain")):
        noise = []
        for layout, s in summary.items():
            rows = sorted((c for c in cells if c["layout"] == layout),
                          key=lambda c: c["num_uavs"])
            sizes = np.array(s["sizes"], dtype=float)
            sizes_all.update(s["sizes"])
            y, err = _best_gains(rows, key)
            noise.append(err)
            style = dict(marker=markers[layout], color=colours[layout], capsize=3, ls="none")
            ax.errorbar(sizes, y, yerr=err, label=f"{layout}: best deviation", **style)
            learned = [c["learned_mean"] for c in rows]
            has = np.array([m is not None for m in learned], dtype=bool)
            if has.any():
                ly = np.array([m[key] for m in learned if m is not None])
                le = np.array([m[key + "_ci95"] for m in learned if m is not None])
                noise.append(le)
                # beside the best deviation's point (x 1.12), not under it
                ax.errorbar(sizes[has] * 1.12, ly, yerr=le, mfc="white", alpha=0.8,
                            label=f"{layout}: learned best response", **style)
            fit = s["fits"]["best_own" if key == "own_gain" else "best_swarm"]
            if fit is not None:
                xs = np.geomspace(sizes.min(), sizes.max(), 20)
                ax.plot(xs, np.exp(fit["intercept"]) * xs ** fit["slope"], lw=1,
                        color=colours[layout], label=f"{layout} fit: slope"
                        f" {fit['slope']:+.2f} ± {fit['slope_ci95']:.2f}")
        finite = np.concatenate(noise) if noise else np.array([])
        finite = finite[np.isfinite(finite) & (finite > 0)]
        linthresh = float(finite.min()) if finite.size else 1e-3
        ax.set_yscale("symlog", linthresh=linthresh, linscale=0.7)
        _symlog_ticks(ax, linthresh)
        ax.axhline(0.0, color="k", lw=0.8, ls="--", label="no gain (0)")
        ax.axhspan(-linthresh, linthresh, color="0.9", zorder=0,
                   label=f"grey band: |gain| < {linthresh:.2g} s (the smallest CI"
                         " half-width):\nthe axis is linear inside it, logarithmic outside")
    for ax, title in ((axes[0], "gain of the deviator's own cost"),
                      (axes[1], "gain of the swarm's average AoI")):
        plain_log_ticks(ax, sorted(sizes_all))
        ax.set_xlabel("swarm size I (UAVs)")
        ax.set_ylabel("gain [s] (> 0: the deviation pays; 95% CI)")
        ax.set_title(title, fontsize=PANEL_TITLE_SIZE)
        ax.grid(alpha=0.3, which="major")
        # under the panel: inside, the band's two-line entry covered the CIs above 0
        ax.legend(fontsize=LEGEND_SIZE, loc="upper center", bbox_to_anchor=(0.5, -0.14),
                  ncol=2)
    return fig


def changed_settings(learner: PPOConfig) -> str:
    """The learner's settings that differ from PPOConfig's defaults, as text."""
    default = to_mapping(PPOConfig())
    diff = [f"{k} = {v}" for k, v in to_mapping(learner).items() if default[k] != v]
    return ", ".join(diff) or "none"


def report_page(cells, summary, cfg: CertifyConfig, learner: PPOConfig, scenario,
                run: dict[str, Any], wall: float) -> str:
    """The Markdown page of a finished grid."""
    sets = " ".join([*(["--budget", run["budget"]] if run.get("budget", "full") != "full"
                       else []), *(f"--set {shlex.quote(p)}" for p in run["overrides"])])
    model = cells[0].get("polling", UNRECORDED_POLLING) if cells else DEFAULT_POLLING
    rule = polling_model(model).controller
    lines = [
        "# ε-Nash certificates of the mean-field equilibrium for finite swarms",
        "",
        "Written by `mfaoi-compare certify` (compare/certify/certificates.py; issue 15). UAVs 1"
        " … I − 1"
        f" fly the MFG controller (v* with {rule}; solver.polling = {model}), UAV 0"
        " deviates; the"
        " gain is undeviated minus deviated cost (positive: deviating pays), paired over the"
        " same common-random-number episodes, mean ± 95% CI. *Own cost*: UAV 0's MFG running"
        " cost realised in the simulator, per slot (ε/2)|v|²Δt − (age its lone deliveries"
        " removed)/J, averaged over the slots (s); *swarm*: the average AoI (s).",
        "",
        f"- command: `mfaoi-compare certify --solution {run['solution']} {sets} --out OUT`",
        f"- base scenario: J = {scenario.num_sensors}, L = {scenario.area:g} m,"
        f" {scenario.episode_slots} slots, seed {scenario.seed}; sizes {cfg.sizes}, layouts"
        f" {cfg.layouts}",
        f"- budget: {cfg.eval_episodes} evaluation episodes per deviation,"
        f" {cfg.select_episodes} selection episodes (another seed), learned best response"
        f" {cfg.train_episodes} training episodes × {cfg.seeds} seed(s) for"
        f" I ≤ {cfg.learn_max_uavs} (`ppo` settings changed from the defaults:"
        f" {changed_settings(learner)})",
        f"- machine: {platform.platform()}, {os.cpu_count()} cores, one torch thread;"
        f" load {run['load_start']:.1f} at the start, {run['load_end']:.1f} at the end; wall"
        f" time {wall / 60:.1f} min (from the first start)",
        "",
        "## The slope of the gain with I (log-log least squares, 95% CI)",
        "",
        "| layout | best deviation, own cost | best deviation, swarm | best motion-only"
        " deviation, own cost | learned, own cost |",
        "|---|---|---|---|---|",
    ]
    for layout, s in summary.items():
        f = s["fits"]
        lines.append(f"| {layout} | {slope_text(f['best_own'])} | {slope_text(f['best_swarm'])}"
                     f" | {slope_text(f.get('motion_own'))} | {slope_text(f.get('learned_own'))}"
                     " |")
    lines += ["", "A slope is fitted over the sizes whose gain is resolved above 0 (gain"
              " larger than its CI half-width). Theory (ε-Nash with ε = O(1/√I)) says −0.5 or"
              " steeper for the deviations the mean-field game is a game in: its control is the"
              " velocity, the polling rule is part of the model (the motion-only deviations"
              " `hover`, `myopic`). A deviation that also changes how UAV 0 polls (`mfg-max`,"
              " `mfg-aware`, `greedy`, the learned one) measures how exploitable that fixed rule"
              " is, which the MFG's Nash property does not bound.",
              "",
              "## Every cell", "",
              "| layout | I | undeviated AoI, s | deviation | own gain, s | swarm gain, s |",
              "|---|---|---|---|---|---|"]
    for r in table_rows(cells):
        name = f"**{r['deviation']}**" if r["best"] else r["deviation"]
        lines.append(f"| {r['layout']} | {r['num_uavs']} | {r['undeviated_swarm_aoi']:.3f} |"
                     f" {name} | {ci_text(r['own_gain'], r['own_gain_ci95'])} |"
                     f" {ci_text(r['swarm_gain'], r['swarm_gain_ci95'])} |")
    lines += ["", "Bold: the cell's best deviation (the learned one, or the hand-designed one"
              " chosen on the selection episodes). `hover`: the MFG's polls, speed 0;"
              " `myopic`: the MFG's polls, flying toward the polled sensor at greedy's myopic"
              " best speed; `mfg-max`: v* with max-weight polling;"
              " `mfg-aware`: v* polling argmax A_j p_0j Π_k (1 − c π_kj p_kj), the max-weight"
              " rule discounted by the others' chance to deliver the sensor first;"
              " `mfg-reply`: v* polling argmax_j r_j p_0j Π_{k polling j} (1 − c p_kj), the best"
              " reply to the others' polls this slot (against the matching controller: to the"
              " population's assignment).", "",
              "![gains](certify.png)", "",
              "Signed gains with their 95% CIs (below 0: the deviation loses); the y axis is"
              " logarithmic beyond the smallest CI half-width and linear within it (the grey"
              " band), so a CI through 0 crosses the dashed zero line.", ""]
    return "\n".join(lines)
