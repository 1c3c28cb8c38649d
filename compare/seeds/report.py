"""The aggregate of a multi-seed folder: the per-run CSV, the IQM table, the probabilities of
improvement, the paired episode-level CIs, the marl-eval JSON, the training curves and the
report's Markdown (:func:`write_aggregate`), and the copy of them into the docs
(:func:`publish`). It reads the records (:mod:`compare.seeds.table`) only.
"""

from __future__ import annotations

import shutil
from pathlib import Path
from typing import Any

import torch

from compare.pages.claims import claim_rows, claims_markdown
from compare.plots import plot_seed_curves
from compare.seeds.cells import CELLS, has_result
from compare.seeds.marl_eval import write_marl_eval
from compare.seeds.plan import Plan
from compare.seeds.table import (
    Table,
    code_line,
    csv_text,
    environment_line,
    run_seconds,
    samples,
)
from compare.stats import iqm_interval, mean_ci95, mean_interval, probability_of_improvement
from mfg.plots import MARKERS, note_coinciding, save_figure, subplots
from mfg.runs.results import staged_folder, write_marker, write_text
from rl.methods import variant

# The references each method is compared with: on the full task, and on the discrete variant.
REFERENCES = {False: ("mfhppo", "madqn", "matching", "greedy", "rstd"),
              True: ("mfhppo-hover", "greedy-hover")}
# The strongest hand rule, each IQM's second ratio where a plan runs it (issue 21's heuristic)
BEST_RULE = "matching"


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
    floor, lower = table.floor_mean, table.bound_mean
    rule = iqm_interval(table.scores(BEST_RULE)).value if BEST_RULE in table.results else None
    for m in methods:
        sc = table.scores(m)
        q, mu = iqm_interval(sc), mean_interval(sc)
        iqm_rows.append([m, len(sc), plan.episodes_for(m), q.value, q.low, q.high, mu.value,
                         mu.low, mu.high, " ".join(f"{v:.3f}" for v in sc[:, 0]),
                         q.value / floor, q.value / lower,
                         "" if rule is None else q.value / rule])
    write_text(out / "iqm.csv", csv_text(("method", "runs", "train_episodes", "iqm", "iqm_low",
                                          "iqm_high", "mean", "mean_low", "mean_high",
                                          "per_seed_means", "iqm_over_floor",
                                          "iqm_over_bound", f"iqm_over_{BEST_RULE}"),
                                         iqm_rows))
    poi_rows, paired_rows = [], []
    for m in methods:
        for r in REFERENCES[variant(m).discrete]:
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
        task = plan.task + ("_discrete_hover" if variant(m).discrete else "")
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


def plot_curves(path: Path, table: Table) -> None:
    """Fig. 4 over seeds: the median training AoI per episode and the band between the lowest
    and highest seed (and the interquartile band), one colour per learner."""
    fig, ax = subplots(figsize=(7, 4.2), constrained_layout=True)
    medians = {}
    for k, m in enumerate(m for m in table.plan.methods if not variant(m).sampled):
        # (a sampled method is the same training as its mode-scored sibling)
        runs = [r["curve"] for r in table.results.get(m, {}).values() if r["curve"]]
        if runs:
            # each its own marker, every other one a larger ring drawn on top: one-batch
            # learners (MAPPO, IPPO) are single points that would otherwise hide one another
            ring = k % 2 == 1
            line = plot_seed_curves(ax, runs, variant(m).label,
                                    marker=MARKERS[k % len(MARKERS)], ms=10 if ring else 6,
                                    mfc="none" if ring else None, zorder=3 if ring else 2)
            medians[variant(m).label] = line.get_ydata()
    ax.set_xlabel("training episode")
    ax.set_ylabel("training average AoI [s]")
    ax.set_title("Training curves: median over seeds, IQR and min-max bands")
    ax.legend(fontsize=8)
    # compares curves of the same length only
    note_coinciding(ax, medians, "s")
    save_figure(fig, path)


def _protocol(plan) -> str:
    """The evaluation protocol in words."""
    if plan.evaluation == "common":
        return (f"every run evaluated on the same {plan.eval_episodes} episodes of seed"
                f" {plan.eval_seed} (common random numbers)")
    return (f"run k of every method evaluated on the same {plan.eval_episodes} episodes of its"
            " own seed k (evaluation = \"per_seed\", common random numbers within a seed)")


def report_markdown(table: Table, iqm_rows, poi_rows, paired_rows) -> str:
    """The report's tables: IQM and mean over seeds, improvement and paired CIs."""
    plan = table.plan
    has_rule = BEST_RULE in table.results  # its ratio column (write_aggregate's last field)
    lines = [f"# {plan.title}", "",
             f"Scenario: {', '.join(f'{k} = {v}' for k, v in plan.settings) or 'defaults'};"
             f" training seeds {', '.join(map(str, plan.seeds))}; {_protocol(plan)}.", "",
             "## Average AoI over seeds [s] (lower is better)", "",
             "IQM and mean over the per-seed means with stratified-bootstrap 95% CIs"
             " (compare/stats.py); the IQM as a ratio to the relaxation floor of the same"
             f" episodes, {table.floor_mean:.3f} s (every poll succeeds, I refreshes per slot,"
             " oldest first: no policy scores below it; rl/floor.py), and to the lower bound"
             f" on every policy's expected score on them, {table.bound_mean:.3f} s (each UAV's"
             " one poll per slot priced, links at their best reachable, the floor where that"
             " is higher; rl/bound.py, docs/model.md)"
             + (f", and to the IQM of the {variant(BEST_RULE).label} (`{BEST_RULE}`), the"
                " strongest hand rule" if has_rule else "") + ".", "",
             "| method | runs | training episodes | IQM [95% CI] | IQM / floor | IQM / bound |"
             + (f" IQM / `{BEST_RULE}` |" if has_rule else "")
             + " mean [95% CI] | per-seed means |",
             "|---|---|---|---|---|---|" + ("---|" if has_rule else "")
             + "---|---|"]
    for m, runs, eps, q, ql, qh, mu, ml, mh, per, ratio, to_bound, to_rule in iqm_rows:
        lines.append(f"| {variant(m).label} (`{m}`) | {runs} | {eps} | {q:.3f} [{ql:.3f},"
                     f" {qh:.3f}] | {ratio:.3f} | {to_bound:.3f} |".replace("| nan |", "| — |")
                     + (f" {to_rule:.3f} |" if has_rule else "")
                     + f" {mu:.3f} [{ml:.3f}, {mh:.3f}] | {per} |")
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


def full_budget_markdown(table: Table, full_path: Path, full: Plan) -> str:
    """How to run ``full`` (the plan of ``full_path`` at its ``[budget]``: the same task at the
    paper's budget) on a Ray cluster, and the CPU time it would take at this page's seconds per
    training episode."""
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
    return (f"The paper's budget ({budgets}; training episodes × seeds) is the `[budget]` of"
            f" `{full_path}`; on a"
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
            f" {wall:.0f} s (finished runs are read back, not redone). {code_line([table])}\n\n"
            "marl-eval's protocol asks for 10× the evaluation episodes in `absolute_metrics`;"
            " every run here is evaluated once, so they hold the same episodes as `step_0`."
            " marl-eval aggregates higher-is-better: use `neg_avg_aoi`.\n")


PUBLISHED = {"report.md": "{name}.md", "training_curves.png": "{name}_curves.png",
             "seeds.csv": "{name}.csv", "iqm.csv": "{name}_iqm.csv",
             "improvement.csv": "{name}_improvement.csv", "paired.csv": "{name}_paired.csv",
             "curves.csv": "{name}_curves.csv", "marl_eval.json": "{name}_marl_eval.json"}


def publish(out: Path, docs: Path, name: str) -> list[Path]:
    """Copy the aggregate into ``docs`` as ``NAME.md`` and its files, and the runs' records into
    ``docs/records/NAME`` (:func:`publish_records`; not the checkpoints)."""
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
    written.append(publish_records(out, docs, name))
    return written


RECORDS = "records"  # docs/reports/records/NAME: the runs' records beside the published page
RECORD_FILES = ("result.json", "config.toml", "seed.txt", "versions.json", "command.json")


def publish_records(out: Path, docs: Path, name: str) -> Path:
    """Copy what the page was computed from into ``docs/records/NAME``: the plan and, of every
    finished run, its result (per-episode scores, curve, provenance) and what made it (config,
    seed, versions, command) -- a few kB a run, no checkpoint or solution. The copy is a seeds
    folder that ``mfaoi-compare claims`` and ``figures`` read (each result checked against the
    plan as in the original), so their pages can be rebuilt from what is committed and each
    seeds page regenerated on its own, in its own session. A previous copy is replaced only if
    this tool wrote it."""
    final = docs / RECORDS / name
    final.parent.mkdir(parents=True, exist_ok=True)
    with staged_folder(final, overwrite=True) as stage:
        write_marker(stage, records_of=str(out))
        shutil.copyfile(out / "plan.toml", stage / "plan.toml")
        for cell in sorted((out / CELLS).iterdir()) if (out / CELLS).is_dir() else ():
            if not has_result(cell):
                continue  # unfinished: the page did not read it either
            (stage / CELLS / cell.name).mkdir(parents=True)
            for file in RECORD_FILES:
                if (cell / file).is_file():
                    shutil.copyfile(cell / file, stage / CELLS / cell.name / file)
    return final
