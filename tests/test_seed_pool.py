"""``mfaoi-compare seeds --workers N [--backend ray]``: runs spread over child processes or Ray
tasks give exactly the runs of the one-at-a-time path; SIGTERM stops the workers after they
checkpoint, and the same command finishes the plan; a failed run is named, the others kept."""

from __future__ import annotations

import csv
import json
import os
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

import pytest

from compare.cli import main
from compare.seeds.plan import load_plan
from compare.seeds.pool import prerequisite

ROOT = Path(__file__).resolve().parents[1]

TINY = """
title = "tiny parallel check"
methods = ["greedy", "mfhppo", "madqn"]
seeds = [0, 1]
[set]
num_uavs = 3
num_sensors = 6
episode_slots = 8
# the learner unguided: guide = auto searches a teacher where motion pays (seed 1 here), and
# these tests time the cells' checkpoints against each other
"ppo.guide" = "none"
[budget]
train_episodes = {episodes}
eval_episodes = 4
"""


def write_plan(folder: Path, episodes: int = 8) -> Path:
    plan = folder / "tiny.toml"
    plan.write_text(TINY.format(episodes=episodes), encoding="utf-8")
    return plan


def runs(out: Path) -> dict[str, tuple[list, list]]:
    """Every finished run's evaluation episodes and training curve."""
    found = {}
    for cell in sorted((out / "cells").glob("[!.]*")):
        r = json.loads((cell / "result.json").read_text(encoding="utf-8"))
        found[cell.name] = (r["avg_aoi"], r["curve"])
    return found


# A heuristic (evaluated in the calling process meanwhile) and a learner (on the workers): every
# learner goes through the same worker code (compare.seeds.cells.run_cell in compare.cell), so
# one learner proves it; MADQN's own resume is test_a_failed_run_...'s.
SOME = "greedy,mfhppo"


@pytest.fixture(scope="module")
def one_at_a_time(tmp_path_factory) -> tuple[Path, Path]:
    root = tmp_path_factory.mktemp("one")
    plan = write_plan(root)
    assert main(["seeds", str(plan), "--out", str(root / "out"), "--methods", SOME]) == 0
    return plan, root / "out"


def test_two_local_workers_give_the_runs_of_one(one_at_a_time, tmp_path):
    plan, serial = one_at_a_time
    out = tmp_path / "out"
    assert main(["seeds", str(plan), "--out", str(out), "--workers", "2", "--methods", SOME]) == 0
    assert len(runs(serial)) == 4 and runs(out) == runs(serial)
    log = (out / "logs" / "mfhppo__seed=1.stdout").read_text(encoding="utf-8")
    assert log.startswith("mfhppo seed 1: ")
    assert "--workers 2`" in (out / "report.md").read_text(encoding="utf-8")


def test_ray_backend_gives_the_runs_of_one(one_at_a_time, tmp_path):
    ray = pytest.importorskip("ray", reason="Ray is not installed (pip install -e '.[ray]')")
    plan, serial = one_at_a_time
    out = tmp_path / "out"
    ray.init(num_cpus=2, include_dashboard=False)  # the command joins this running instance
    try:
        assert main(["seeds", str(plan), "--out", str(out), "--backend", "ray",
                     "--methods", "mfhppo"]) == 0
    finally:
        ray.shutdown()
    assert runs(out) == {k: v for k, v in runs(serial).items() if k.startswith("mfhppo")}
    # the runs came back as archives: no logs or staging folders are left here
    assert sorted(p.name for p in out.iterdir() if p.name.startswith((".", "logs"))) == []


def rows_of(training: Path) -> int:
    """The iterations a learner's unfinished folder has logged so far."""
    metrics = training / "metrics.csv"
    return len(metrics.read_text(encoding="utf-8").splitlines()) - 1 if metrics.is_file() else 0


def stop_when(proc: subprocess.Popen, trained: Callable[[], bool], stop: int, out: Path) -> None:
    """Send ``stop`` to the command as soon as ``trained()``, then wait until it and every
    worker it started have ended."""
    deadline = time.monotonic() + 120
    while not trained():
        assert proc.poll() is None and time.monotonic() < deadline, proc.communicate()
        time.sleep(0.1)
    proc.send_signal(stop)
    _, err = proc.communicate(timeout=180)
    assert proc.returncode == (130 if stop == signal.SIGTERM else -signal.SIGKILL), err
    deadline = time.monotonic() + 120
    while subprocess.run(["pgrep", "-f", f"compare.cell seeds {out}"],
                         capture_output=True).stdout:  # no worker outlives the command
        assert time.monotonic() < deadline
        time.sleep(0.2)


# Long enough that both learners log iterations before either finishes (at 80 episodes one run
# took 2 s here, and the stop often came after the end)
EPISODES = 400


def test_a_stop_or_a_kill_ends_the_workers_after_a_checkpoint_and_a_rerun_finishes(tmp_path):
    """SIGTERM: the command stops its workers and exits 130. The same command resumes, and is
    killed (SIGKILL) once it has trained further: it cannot clean up, and its workers end
    themselves (PR_SET_PDEATHSIG) the same way, each after a new checkpoint. The third run
    finishes the plan from there. (One plan stopped twice: half the training of two plans.)"""
    plan = write_plan(tmp_path, episodes=EPISODES)
    out = tmp_path / "out"
    argv = [sys.executable, "-m", "compare.cli", "seeds", str(plan), "--out", str(out),
            "--methods", "mfhppo", "--workers", "2"]
    training = [out / "cells" / f".mfhppo__episodes={EPISODES}__seed={s}.training" for s in (0, 1)]
    stop_when(subprocess.Popen(argv, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                               text=True), lambda: all(rows_of(t) for t in training),
              signal.SIGTERM, out)
    for t in training:  # each learner wrote a checkpoint before it exited
        assert (t / "checkpoint.pt").is_file()
    checkpoints = {t: (t / "checkpoint.pt").stat().st_mtime_ns for t in training}
    resumed = {t: rows_of(t) for t in training}  # the rows its checkpoint holds
    stop_when(subprocess.Popen(argv, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                               text=True), lambda: all(rows_of(t) > resumed[t] for t in training),
              signal.SIGKILL, out)
    for t in training:  # resumed, trained on, and checkpointed again after the kill
        assert (t / "checkpoint.pt").stat().st_mtime_ns > checkpoints[t]
    # the stops are what need a child process; the run that finishes goes in this one (one
    # start-up fewer), its workers child processes as before
    assert main(argv[3:]) == 0
    finished = runs(out)
    assert len(finished) == 2
    curve = finished[f"mfhppo__episodes={EPISODES}__seed=0"][1]
    assert curve[-1][0] == EPISODES and [e for e, _ in curve] == sorted({e for e, _ in curve})


def test_a_failed_run_is_named_and_the_others_are_kept(tmp_path, capsys):
    plan = write_plan(tmp_path)
    out = tmp_path / "out"
    assert main(["seeds", str(plan), "--out", str(out), "--methods", "greedy"]) == 0
    broken = out / "cells" / ".madqn__episodes=8__seed=1.training"
    broken.mkdir(parents=True)
    (broken / "checkpoint.pt").write_bytes(os.urandom(256))  # resumed, and refused
    assert main(["seeds", str(plan), "--out", str(out), "--workers", "2",
                 "--methods", "greedy,madqn"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1
    assert "1 of the 2 runs left to do failed (first: madqn seed 1: exit code 2:" in err[0]
    assert len(runs(out)) == 3  # every other run finished and is kept
    assert (broken / "checkpoint.pt").stat().st_size == 256  # nothing of the user's deleted


@pytest.mark.parametrize("extra, message", [
    (["--workers", "0"], "--workers = 0 is out of range: allowed [1, 1024]"),
    (["--ray-address", "auto"], "--ray-address needs --backend ray"),
])
def test_bad_worker_options_are_one_line(tmp_path, capsys, extra, message):
    plan = write_plan(tmp_path)
    assert main(["seeds", str(plan), "--out", str(tmp_path / "out"), *extra]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and message in err[0]
    assert not (tmp_path / "out").exists()


def test_a_sampled_run_waits_for_the_run_that_trains_its_actor(tmp_path):
    path = tmp_path / "p.toml"
    path.write_text('title = "t"\nmethods = ["mappo", "mappo-sampled", "ippo-sampled",'
                    ' "mfhppo"]\nseeds = [0, 1]\n', encoding="utf-8")
    plan = load_plan(path)
    assert prerequisite(plan, "mappo-sampled", 1) == ("mappo", 1)
    assert prerequisite(plan, "ippo-sampled", 1) is None  # no ippo run: it trains its own
    assert prerequisite(plan, "mfhppo", 0) is None


def test_a_reduced_plan_page_gives_the_paper_budget_command_and_its_cost(tmp_path, capsys):
    full = TINY.format(episodes=3000).replace("title", 'name = "tiny"\ntitle', 1)
    plan = tmp_path / "tiny.toml"
    plan.write_text(full + "[budgets.here]\ntrain_episodes = 8\n", encoding="utf-8")
    out = tmp_path / "out"
    assert main(["seeds", str(plan), "--budget", "here", "--out", str(out),
                 "--methods", "greedy,mfhppo"]) == 0
    report = (out / "report.md").read_text(encoding="utf-8")
    assert f"{plan} --out {out} --budget here" in report  # the command that made the page
    command = (f"mfaoi-compare seeds {plan} --out results/seeds_tiny"
               " --backend ray --ray-address auto")
    assert f"    {command}\n" in report
    # the twin file of before (tiny_here.toml) is refused with the spelling that replaced it
    capsys.readouterr()
    assert main(["seeds", str(tmp_path / "tiny_here.toml"), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert f"{plan} --budget here" in err and err.count("\n") == 1
    # the cost: this page's seconds per episode × 3000 episodes × 2 seeds of each learner
    # (MADQN is in the full plan but was not run here)
    per_episode = []
    for cell in sorted((out / "cells").glob("mfhppo__*")):
        rows = csv.DictReader((cell / "metrics.csv").read_text(encoding="utf-8").splitlines())
        per_episode.append(sum(float(r["seconds"]) for r in rows) / 8)
    hours = sum(per_episode) / 2 * 3000 * 2 / 3600
    assert (f"about {hours:.1f} CPU-hours (without `madqn`: not run here), one core per run"
            in report)
