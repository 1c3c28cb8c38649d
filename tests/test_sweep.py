"""mfaoi-sweep: the tiny heuristic grid runs locally and on Ray (local mode) to the same merged
table; finished cells are kept, killed, half-written or corrupt ones are redone and never
merged; Ctrl-C leaves no staging folder and no process behind; bad input exits 2, one line."""

import csv
import json
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import pytest

from compare.engine import planning
from compare.engine.cell_runs import cell_commands
from compare.engine.cells import inspect_cell
from compare.engine.cli import main as sweep_main
from compare.engine.folder import SweepDir
from compare.engine.hashing import file_sha256, grid_sha256
from compare.engine.planning import concrete, plan
from compare.engine.table import METRICS, table
from compare.experiments import load_experiment

ROOT = Path(__file__).resolve().parents[1]
TINY = ROOT / "experiments" / "tiny.toml"
METRIC_COLUMNS = ("experiment", "method", "num_uavs", "seed", "status", *METRICS)

# The local run happens in a fresh interpreter so that it can report what it imported.
_REPORT_IMPORTS = ("import json, sys; from compare.engine.cli import main; rc = main(sys.argv[1:]);"
                   " print(json.dumps({'rc': rc, 'ray': 'ray' in sys.modules}))")


@pytest.fixture(scope="module")
def local_sweep(tmp_path_factory):
    out = tmp_path_factory.mktemp("local") / "sweep"
    proc = subprocess.run([sys.executable, "-c", _REPORT_IMPORTS, str(TINY), "--out", str(out),
                           "--workers", "2"], capture_output=True, text=True, timeout=180,
                          cwd=ROOT)
    assert proc.returncode == 0, proc.stderr
    return out, json.loads(proc.stdout.splitlines()[-1])


def rows(out: Path) -> list[dict]:
    return json.loads((out / "results.json").read_text())["rows"]


def metric_rows(out: Path) -> list[tuple]:
    return [tuple(r[c] for c in METRIC_COLUMNS) for r in rows(out)]


def copy_of(local_sweep, tmp_path: Path) -> Path:
    dst = tmp_path / "sweep"
    shutil.copytree(local_sweep[0], dst)
    return dst


def cell_dirs(out: Path) -> dict[str, Path]:
    return {p.name: p for p in (out / "cells").iterdir() if not p.name.startswith(".")}


def markers_mtime(out: Path) -> dict[str, int]:
    return {k: (p / "cell.json").stat().st_mtime_ns for k, p in cell_dirs(out).items()}


def test_local_sweep_merges_every_cell_without_importing_ray(local_sweep):
    out, report = local_sweep
    assert report == {"rc": 0, "ray": False}
    table = rows(out)
    assert [(r["method"], r["num_uavs"]) for r in table] == [
        ("rstd", 2), ("rstd", 3), ("greedy", 2), ("greedy", 3)]
    for r in table:
        assert r["status"] == "done" and r["error"] == ""
        assert r["num_sensors"] == 8 and r["episode_slots"] == 10 and r["seed"] == 0
        summary = json.loads((out / r["folder"] / "run" / "summary.json").read_text())
        assert {m: r[m] for m in METRICS} == {m: summary[m] for m in METRICS}
        assert r["episodes"] == 6 and r["wall_time_s"] > 0
        marker = json.loads((out / r["folder"] / "cell.json").read_text())
        assert marker["returncodes"] == [0] and marker["cell"]["method"] == r["method"]
        # the one child command ran the step in process, its step log as before
        assert marker["child"] == ["{python}", "-m", "compare.cell", "sweep", "{cell}"]
        # ... with the step's own sys.argv, as python -m rl.cli would have (train-rl records it)
        argv = json.loads((out / r["folder"] / "run" / "command.json").read_text())["argv"]
        assert argv[0].endswith("rl/cli.py") and argv[1:3] == ["--algo", r["method"]]
        listed = {f["path"]: f for f in marker["files"]}
        assert {"run/summary.json", "run/config.toml", "logs/0.stderr"} <= set(listed)
        # the child's own logs were still being written when the marker was: never listed
        assert (out / r["folder"] / "logs" / "cell.stderr").is_file()
        assert not {"logs/cell.stdout", "logs/cell.stderr", "logs/outcome.json"} & set(listed)
        assert listed["run/summary.json"]["sha256"] == file_sha256(
            out / r["folder"] / "run" / "summary.json")
    # The CSV carries the same values, floats to the last digit.
    with open(out / "results.csv", newline="") as fh:
        csv_rows = list(csv.DictReader(fh))
    assert [float(c["avg_aoi_mean"]) for c in csv_rows] == [r["avg_aoi_mean"] for r in table]
    assert [c["status"] for c in csv_rows] == ["done"] * 4
    assert (out / "tiny.toml").read_text() == TINY.read_text()
    assert json.loads((out / "sweep.json").read_text())["budget"]["eval_episodes"] == 6
    assert not list((out / "cells").glob(".*"))


def test_a_second_sweep_keeps_finished_cells(local_sweep, tmp_path, capsys):
    out = copy_of(local_sweep, tmp_path)
    before = markers_mtime(out)
    assert sweep_main([str(TINY), "--out", str(out), "--workers", "1"]) == 0
    assert "4 of 4 cells kept, 0 to run" in capsys.readouterr().err
    assert markers_mtime(out) == before
    assert metric_rows(out) == metric_rows(local_sweep[0])


def test_a_cell_finished_before_its_record_command_is_kept_not_redone(local_sweep, tmp_path,
                                                                      capsys):
    """A trajectories cell finished before the pages' simulations became cell commands has a
    marker without the last ``compare.simulations`` command: the tiny sweep's cells are such
    cells for the same grid drawn as trajectories (the figure is not part of the grid). Kept,
    listed without a record; the next sweep runs nothing."""
    from compare.evaluation.page_records import TRAJECTORY, read_record

    out = copy_of(local_sweep, tmp_path)
    before = markers_mtime(out)
    drawn = tmp_path / "tiny.toml"
    drawn.write_text(TINY.read_text().replace('figure = "aoi_vs"', 'figure = "trajectories"'))
    jobs = plan(load_experiment(drawn), load_experiment(drawn).budget)
    assert all(job.commands[-1][1:3] == ("-m", "compare.simulations") for job in jobs)
    assert sweep_main([str(drawn), "--out", str(out), "--workers", "1"]) == 0
    assert "4 of 4 cells kept, 0 to run" in capsys.readouterr().err
    assert markers_mtime(out) == before
    assert all(read_record(cell, TRAJECTORY) is None for cell in cell_dirs(out).values())


def test_a_cell_of_the_old_runner_counts_as_finished(local_sweep, tmp_path, capsys):
    """A cell finished by the runner of before (one child process per command, no ``child``
    in its marker, no job file nor child logs) is kept, not redone."""
    out = copy_of(local_sweep, tmp_path)
    for cell in cell_dirs(out).values():
        marker = json.loads((cell / "cell.json").read_text())
        for name in ("job.json", "logs/cell.stdout", "logs/cell.stderr", "logs/outcome.json"):
            (cell / name).unlink()
        old = {k: v for k, v in marker.items() if k != "child"} | {
            "format": 1, "files": [f for f in marker["files"] if f["path"] != "job.json"]}
        (cell / "cell.json").write_text(json.dumps(old))
    before = markers_mtime(out)
    assert sweep_main([str(TINY), "--out", str(out), "--workers", "1"]) == 0
    assert "4 of 4 cells kept, 0 to run" in capsys.readouterr().err
    assert markers_mtime(out) == before


def test_the_copied_experiment_file_resumes_the_sweep(local_sweep, tmp_path, capsys):
    out = copy_of(local_sweep, tmp_path)
    renamed = tmp_path / "renamed.toml"  # another name: the cells are still the same cells
    shutil.copy(TINY, renamed)
    for experiment in (out / "tiny.toml", renamed):
        assert sweep_main([str(experiment), "--out", str(out), "--dry-run"]) == 0
        assert [line.split("\t")[1] for line in capsys.readouterr().out.splitlines()] == [
            "done"] * 4


def test_budget_and_seed_flags_override_the_file(local_sweep, tmp_path, capsys):
    out = copy_of(local_sweep, tmp_path)
    assert sweep_main([str(TINY), "--out", str(out), "--seeds", "0,5", "--dry-run"]) == 0
    states = [line.split("\t") for line in capsys.readouterr().out.splitlines()]
    assert len(states) == 8
    assert sorted(s for _, s in states) == ["done"] * 4 + ["to run"] * 4
    # A new evaluation budget changes every heuristic command: nothing old counts.
    assert sweep_main([str(TINY), "--out", str(out), "--eval-episodes", "3", "--dry-run"]) == 0
    assert [line.split("\t")[1] for line in capsys.readouterr().out.splitlines()] == [
        "to run"] * 4
    # The training budget does not touch heuristic commands.
    assert sweep_main([str(TINY), "--out", str(out), "--train-episodes", "7", "--dry-run"]) == 0
    assert [line.split("\t")[1] for line in capsys.readouterr().out.splitlines()] == [
        "done"] * 4


_KILL_THE_WORKER = "import os, signal; os.kill(os.getppid(), signal.SIGKILL)"
_DIE_MIDWAY = ("import os, pathlib, signal, sys; pathlib.Path(sys.argv[1], 'half').write_text('x');"
               " print('about to die', file=sys.stderr, flush=True);"
               " os.kill(os.getpid(), signal.SIGKILL)")


def failing_first(victims: dict[str, str]):
    """``cell_commands`` with a deadly command first for each victim (key -> Python code)."""
    def commands(cell, budget):
        extra = [[sys.executable, "-c", victims[cell.key], "{cell}"]] if cell.key in victims \
            else []
        return extra + cell_commands(cell, budget)
    return commands


def test_ray_local_mode_gives_the_same_table(local_sweep, tmp_path, monkeypatch, capsys):
    """Two cells fail on the first Ray sweep (one kills the Ray worker running it, one dies
    itself); the second sweep completes them to the local table. Failing two cells at no cost
    keeps this test at two rounds of real cells on two CPUs."""
    ray = pytest.importorskip("ray", reason="Ray is not installed (pip install -e '.[ray]')")
    out = tmp_path / "ray"
    crash, die = sorted(cell_dirs(local_sweep[0]))[:2]
    argv = [str(TINY), "--out", str(out), "--backend", "ray"]
    scratch_before = set(_scratch_folders())
    ray.init(num_cpus=2, include_dashboard=False)  # the sweep uses this running instance
    try:
        monkeypatch.setattr(planning, "cell_commands",
                            failing_first({crash: _KILL_THE_WORKER, die: _DIE_MIDWAY}))
        assert sweep_main(argv) == 1
        assert sorted(r["status"] for r in rows(out)) == ["done", "done", "failed", "failed"]
        failures = {k: json.loads((out / "failed" / f"{k}.json").read_text())
                    for k in (crash, die)}
        assert failures[crash]["error"].startswith("ray: The worker died")
        assert failures[die]["error"] == "command 1 killed by SIGKILL: about to die"
        monkeypatch.setattr(planning, "cell_commands", cell_commands)
        capsys.readouterr()
        assert sweep_main(argv) == 0
        assert "2 of 4 cells kept, 2 to run" in capsys.readouterr().err
    finally:
        ray.shutdown()
    assert metric_rows(out) == metric_rows(local_sweep[0])
    assert not list((out / "cells").glob(".*")) and not list((out / "failed").iterdir())
    # Only the task whose worker was killed could not remove its scratch folder.
    left = set(_scratch_folders()) - scratch_before
    for p in left:
        shutil.rmtree(p)
    assert [p.name.startswith(f"mfaoi-{crash}-") for p in left] == [True]


def _scratch_folders() -> list[Path]:
    """Where Ray tasks on this machine run their cells; not CasADi's compile folders
    (``mfaoi-hamiltonian-*``), which solves running beside this test make and remove."""
    return [p for p in Path(tempfile.gettempdir()).glob("mfaoi-*")
            if not p.name.startswith("mfaoi-hamiltonian-")]


def test_killed_and_corrupt_cells_are_redone_by_the_next_sweep(local_sweep, tmp_path,
                                                              monkeypatch, capsys):
    out = copy_of(local_sweep, tmp_path)
    victim = next(k for k in cell_dirs(out) if k.startswith("greedy") and "num_uavs=3" in k)
    shutil.rmtree(out / "cells" / victim)
    stale = out / "cells" / f".{victim}.partial-deadbeef"  # left by a sweep killed with -9
    (stale / "run").mkdir(parents=True)
    kept = markers_mtime(out)

    monkeypatch.setattr(planning, "cell_commands", failing_first({victim: _DIE_MIDWAY}))
    assert sweep_main([str(TINY), "--out", str(out), "--workers", "2"]) == 1
    assert "removed stale staging folder" in capsys.readouterr().err
    row = next(r for r in rows(out) if r["folder"] is None)
    assert row["status"] == "failed" and row["avg_aoi_mean"] is None
    assert row["error"] == "command 1 killed by SIGKILL: about to die"
    failure = json.loads((out / "failed" / f"{victim}.json").read_text())
    assert failure["returncodes"] == [-signal.SIGKILL] and "about to die" in failure["stderr_tail"]
    assert not (out / "cells" / victim).exists() and not list((out / "cells").glob(".*"))
    assert markers_mtime(out) == kept  # the others were not touched

    # --only-missing leaves a recorded failure alone.
    assert sweep_main([str(TINY), "--out", str(out), "--only-missing"]) == 1
    assert ("3 of 4 cells kept, 0 to run, 1 failed ones not retried (--only-missing)"
            in capsys.readouterr().err)
    assert [r["status"] for r in rows(out)].count("failed") == 1

    # The next sweep redoes the killed cell, and a cell corrupted meanwhile, in one go.
    monkeypatch.undo()
    corrupt = next(k for k in kept if k.startswith("rstd"))
    _corrupt(out / "cells" / corrupt, "summary unparsable, same size")
    assert sweep_main([str(TINY), "--out", str(out), "--workers", "2"]) == 0
    err = capsys.readouterr().err
    assert f"redo {corrupt}: run/summary.json is not valid JSON" in err
    assert "2 of 4 cells kept, 2 to run" in err
    assert metric_rows(out) == metric_rows(local_sweep[0])
    assert not (out / "failed" / f"{victim}.json").exists()


def test_plan_gives_gpus_to_learners_only_and_portable_commands(tmp_path):
    exp = tmp_path / "mixed.toml"
    exp.write_text('title = "t"\nfigure = "learning_curves"\nmethods = ["rstd", "mfhppo"]\n'
                   'seeds = [3]\n[budget]\ntrain_episodes = 11\neval_episodes = 2\n')
    experiment = load_experiment(exp)
    heuristic, learner = plan(experiment, experiment.budget, cpus=2, gpus=0.5)
    assert (heuristic.num_cpus, heuristic.num_gpus) == (2, 0.0)
    assert (learner.num_cpus, learner.num_gpus) == (2, 0.5)
    (argv,) = learner.commands
    assert argv[0] == "{python}" and argv[-2:] == ("--out", "{cell}/run")
    assert argv[argv.index("--train-episodes") + 1] == "11"
    assert concrete(argv, tmp_path, "/py")[0] == "/py"
    assert concrete(argv, tmp_path, "/py")[-1] == f"{tmp_path}/run"


def _corrupt(folder: Path, how: str) -> None:
    summary = folder / "run" / "summary.json"
    if how == "marker bad JSON":
        (folder / "cell.json").write_text('{"format": 1, "cell": ')
    elif how == "marker missing":
        (folder / "cell.json").unlink()
    elif how == "summary missing":
        summary.unlink()
    elif how == "summary unparsable, same size":  # passes the size check, fails the parse
        summary.write_bytes(b"x" * summary.stat().st_size)
    elif how == "summary without the metric":
        summary.write_text(json.dumps({"avg_aoi_mean": None}))


def test_corrupt_cell_folders_are_never_merged(local_sweep, tmp_path):
    out = copy_of(local_sweep, tmp_path)
    hows = ["marker bad JSON", "marker missing", "summary missing",
            "summary unparsable, same size"]
    for folder, how in zip([p for _, p in sorted(cell_dirs(out).items())], hows, strict=True):
        _corrupt(folder, how)
    jobs = plan(load_experiment(TINY), load_experiment(TINY).budget)
    assert [r["status"] for r in table(jobs, SweepDir(out))] == ["missing"] * 4
    extra = tmp_path / "extra"
    shutil.copytree(local_sweep[0] / "cells" / jobs[0].key, extra)
    _corrupt(extra, "summary without the metric")
    state = inspect_cell(extra, jobs[0])
    assert not state.valid and "run/summary.json" in state.reason


def _processes_mentioning(text: str) -> list[str]:
    found = []
    for proc in Path("/proc").iterdir():
        try:
            cmdline = (proc / "cmdline").read_bytes().replace(b"\0", b" ").decode()
        except (OSError, UnicodeDecodeError):
            continue
        if text in cmdline and proc.name != str(os.getpid()):
            found.append(cmdline)
    return found


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_ctrl_c_or_sigterm_stops_cleanly(tmp_path, sig):
    out = tmp_path / "sweep"
    proc = subprocess.Popen([sys.executable, "-m", "compare.engine", str(TINY), "--out", str(out),
                             "--workers", "2"], cwd=ROOT, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 60
    while not list(out.glob("cells/.*.partial-*/logs/0.stderr")):
        assert time.monotonic() < deadline and proc.poll() is None, "no cell started"
        time.sleep(0.05)
    time.sleep(0.5)  # the commands are running now
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130
    assert err.splitlines()[-1] == "mfaoi-sweep: interrupted"
    assert not list(out.rglob("*partial*"))
    assert not _processes_mentioning(str(out))
    table = rows(out)
    assert {r["status"] for r in table} <= {"done", "missing"} and len(table) == 4
    assert sum(r["status"] == "done" for r in table) == len(list((out / "cells").iterdir()))


@pytest.mark.slow
def test_ctrl_c_stops_a_ray_sweep_cleanly(tmp_path):
    """As above on the Ray backend (its own local instance): the cancel reaches each running
    task, which kills its commands and removes its scratch folder."""
    pytest.importorskip("ray", reason="Ray is not installed (pip install -e '.[ray]')")
    out, before = tmp_path / "sweep", set(_scratch_folders())
    proc = subprocess.Popen([sys.executable, "-m", "compare.engine", str(TINY), "--out", str(out),
                             "--workers", "2", "--backend", "ray"], cwd=ROOT,
                            stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 120
    while not [p for p in set(_scratch_folders()) - before if (p / "logs" / "0.stderr").exists()]:
        assert time.monotonic() < deadline and proc.poll() is None, "no cell started"
        time.sleep(0.05)
    started = set(_scratch_folders()) - before
    time.sleep(0.5)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    assert not [p for p in started if p.exists()]
    assert not [cmd for p in started for cmd in _processes_mentioning(p.name)]
    assert not list(out.rglob("*partial*"))
    assert {r["status"] for r in rows(out)} <= {"done", "missing"}


@pytest.mark.parametrize("args, fragment", [
    (["/no/such/experiment.toml"], "does not exist"),
    (["{bad_toml}"], "is not valid TOML"),
    (["{tiny}", "--backend", "dask"], "invalid choice: 'dask'"),
    (["{tiny}", "--seeds", "0,x"], "--seeds '0,x': expected integers >= 0"),
    (["{tiny}", "--seeds", "1,1"], "repeats a seed"),
    (["{tiny}", "--workers", "0"], "--workers = 0 is out of range"),
    (["{tiny}", "--ray-address", "auto"], "--ray-address needs --backend ray"),
])
def test_bad_input_exits_2_with_one_line(tmp_path, capsys, args, fragment):
    bad = tmp_path / "bad.toml"
    bad.write_text("title = \n")
    out = tmp_path / "out"
    argv = [a.format(bad_toml=bad, tiny=TINY) for a in args] + ["--out", str(out)]
    assert exit_code(argv) == 2
    err = capsys.readouterr().err
    assert err.startswith("mfaoi-sweep: error:") and err.count("\n") == 1 and fragment in err
    assert not out.exists()


def exit_code(argv: list[str]) -> int:
    """What the shell would see: argparse errors leave by SystemExit, the rest by return."""
    try:
        return sweep_main(argv)
    except SystemExit as exc:
        return exc.code


def test_long_cell_names_stay_unique_and_fit_a_file_name():
    """Big grids make long readable names; past KEY_MAX they end in a hash of the whole name."""
    from compare.experiments import KEY_MAX, Cell

    base = tuple((f"setting_{i}", 1000.0 + i) for i in range(20))
    short = Cell("e", "rstd", (("num_uavs", 10),), 0)
    assert short.key == "rstd__num_uavs=10__seed=0"  # short names are unchanged
    a = Cell("e", "rstd", base + (("last", 1),), 0)
    b = Cell("e", "rstd", base + (("last", 2),), 0)
    assert len(a.key) == KEY_MAX and len(b.key) == KEY_MAX and a.key != b.key
    assert a.key == Cell("e", "rstd", base + (("last", 1),), 0).key  # deterministic
    assert a.key.startswith("rstd__setting_0=1000")


def tree_bytes(root: Path) -> dict[str, bytes]:
    """Every file under ``root`` with its bytes (hidden ones, the lock file, included)."""
    return {p.relative_to(root).as_posix(): p.read_bytes()
            for p in sorted(root.rglob("*")) if p.is_file()}


def test_another_experiments_sweep_folder_is_refused_untouched(local_sweep, tmp_path):
    """issue 11: a sweep into another experiment's folder used to replace its results.csv."""
    out = copy_of(local_sweep, tmp_path)
    other = tmp_path / "other.toml"  # another name, and other cells (another grid)
    other.write_text(TINY.read_text().replace("num_uavs = [2, 3]", "num_uavs = [4]"))
    before = tree_bytes(out)
    proc = subprocess.run([sys.executable, "-m", "compare.engine", str(other), "--out", str(out),
                           "--workers", "1"], capture_output=True, text=True, timeout=120,
                          cwd=ROOT)
    assert proc.returncode == 2, proc.stderr
    assert proc.stderr.count("\n") == 1 and proc.stderr.startswith("mfaoi-sweep: error:")
    assert "'tiny'" in proc.stderr and "'other'" in proc.stderr
    assert tree_bytes(out) == before  # results.csv byte for byte, and nothing added
    assert not (out / "other.toml").exists()
    # --dry-run is refused the same way (it would list the other experiment's cells as to run).
    assert exit_code([str(other), "--out", str(out), "--dry-run"]) == 2
    assert tree_bytes(out) == before


def test_the_same_experiment_resumes_its_folder(local_sweep, tmp_path, capsys):
    """The same name (an edited file: a new grid value adds a cell), or the same methods,
    settings and grid under another name, resume; so does a folder from before the grid hash
    was recorded in sweep.json (compared with the DIR/NAME.toml it keeps)."""
    out = copy_of(local_sweep, tmp_path)
    edited = tmp_path / "edited" / "tiny.toml"
    edited.parent.mkdir()
    edited.write_text(TINY.read_text().replace("num_uavs = [2, 3]", "num_uavs = [2, 3, 4]"))
    assert sweep_main([str(edited), "--out", str(out), "--dry-run"]) == 0
    states = [line.split("\t")[1] for line in capsys.readouterr().out.splitlines()]
    assert sorted(states) == ["done"] * 4 + ["to run"] * 2
    record = json.loads((out / "sweep.json").read_text())
    assert record["grid_sha256"] == grid_sha256(load_experiment(TINY))
    del record["grid_sha256"]
    (out / "sweep.json").write_text(json.dumps(record))
    renamed = tmp_path / "renamed.toml"
    shutil.copy(TINY, renamed)
    assert sweep_main([str(renamed), "--out", str(out), "--dry-run"]) == 0
    assert [line.split("\t")[1] for line in capsys.readouterr().out.splitlines()] == [
        "done"] * 4
    # A corrupt record cannot be checked: refused, one line.
    (out / "sweep.json").write_text("{not json")
    assert exit_code([str(renamed), "--out", str(out), "--dry-run"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "sweep.json" in err


def test_the_claims_read_a_sweep_folder_as_they_read_a_seeds_folder(local_sweep, capsys):
    """One record reader for every experiment folder (compare.records): a sweep's finished
    cells become the claims' samples with the sweep's own numbers (its results.csv)."""
    from compare.cli import main as compare_main
    from compare.pages.claims import samples_from_cells
    from compare.records import folder_kind, read_sweep

    out, _ = local_sweep
    assert folder_kind(out) == "sweep"
    records = read_sweep(out)
    with (out / "results.csv").open(encoding="utf-8") as fh:
        table = {(r["method"], int(r["num_uavs"])): float(r["avg_aoi_mean"])
                 for r in csv.DictReader(fh)}
    found = samples_from_cells({str(out): (records.experiment, records.cells)})
    assert {(s.method, dict(s.scenario)["num_uavs"]): float(s.scores[0]) for s in found} == table
    capsys.readouterr()
    assert compare_main(["claims", str(out)]) == 0
    page = capsys.readouterr().out
    assert f"- `{out}`: {records.experiment.title} (a sweep: 4 finished cells" in page



def test_the_figures_read_a_sweep_folder(local_sweep, tmp_path, capsys):
    """``mfaoi-compare figures`` reads a sweep as it reads seeds folders (compare.records): the
    tiny grid's cells at I = 2 and 3 are one Fig. 3a family, its points the sweep's numbers."""
    from compare.cli import main as compare_main

    out, _ = local_sweep
    with (out / "results.csv").open(encoding="utf-8") as fh:
        table = {(r["method"], r["num_uavs"]): float(r["avg_aoi_mean"])
                 for r in csv.DictReader(fh)}
    assert compare_main(["figures", str(out), "--out", str(tmp_path / "figs")]) == 0
    assert "Fig. 3b not drawn" in capsys.readouterr().out  # the grid varies I only
    with (tmp_path / "figs" / "seeds_fig3a_uavs.csv").open(encoding="utf-8") as fh:
        points = {(r["method"], r["x"]): float(r["iqm"]) for r in csv.DictReader(fh)}
    assert points == pytest.approx(table, rel=1e-5)  # the page's CSV keeps 6 digits
    page = (tmp_path / "figs" / "seeds_fig3a_uavs.md").read_text(encoding="utf-8")
    assert f"- `{out}`: " in page and "(a sweep: 4 finished cells" in page


def test_an_mfg_cell_solves_the_cooperative_optimum_only_where_its_polling_model_has_one():
    # solve-mfg refuses --mode both for the matching model: its cells solve the Nash game alone
    root = ROOT / "experiments"
    for name, mode in (("nash_vs_cooperative", "both"), ("density_matching", "nash")):
        exp = load_experiment(root / f"{name}.toml")
        for cell in exp.cells():
            solve = cell_commands(cell, exp.budget)[0]
            assert solve[solve.index("--mode") + 1] == mode, (name, cell.key)
