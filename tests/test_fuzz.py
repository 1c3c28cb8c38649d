"""A seeded property-based fuzz of the commands (issue 36): every numeric --set key of the
scenario, its channel and the heuristics at its bounds, just past them, at +- the smallest
normal float and at non-numbers; the progress variable; and damaged solution files. Each
case runs the real command in this process and must end in exit 0, or exit 2 with one line
on stderr, with no traceback and nothing written outside --out.

Seeded (derandomize): CI draws the same cases every run. The counts' upper bounds (100000
UAVs, sensors or slots) are drawn up to SIZE_CAP instead: at the bound a case takes minutes,
not milliseconds (what such a size needs is refused up front by the memory checks)."""

from __future__ import annotations

import contextlib
import dataclasses
import io
import os
import shutil
import sys
import tempfile
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from compare.cli import main as compare_main
from mfg.cli import main as solve_main
from mfg.runs.config import _fields
from mfg.system.scenario import Scenario
from rl.cli import main as train_main
from rl.heuristics import HeuristicConfig
from rl.methods import HEURISTICS

TINIEST = sys.float_info.min  # the smallest normal float, 2.2e-308
SIZE_CAP = 64  # counts are drawn up to this (module docstring)
TINY = {"num_uavs": 2, "num_sensors": 4, "episode_slots": 4}
FUZZ = settings(derandomize=True, deadline=None, database=None,
                suppress_health_check=[HealthCheck.too_slow,
                                       HealthCheck.function_scoped_fixture])


def numeric_keys(cls: type, prefix: str = "") -> list[tuple[str, dataclasses.Field, type]]:
    """(dotted key, field, type) of every int or float setting of ``cls``, nested ones too."""
    keys = []
    for name, (f, typ) in _fields(cls).items():
        if dataclasses.is_dataclass(typ):
            keys += numeric_keys(typ, f"{prefix}{name}.")
        elif typ in (int, float):
            keys.append((prefix + name, f, typ))
    return keys


KEYS = numeric_keys(Scenario) + numeric_keys(HeuristicConfig, "heuristics.")


def edge_values(f: dataclasses.Field, typ: type) -> list[str]:
    """The values at and around a field's range, as typed on the command line."""
    lo, hi = f.metadata.get("lo"), f.metadata.get("hi")
    values = [0, TINIEST, -TINIEST, -1, "nan", "inf", "-inf", "abc", "", "1e400"]
    if lo is not None:
        values += [lo, lo - 1, lo + TINIEST, lo - TINIEST, lo + 1e-12, lo * (1 + 1e-15)]
    if hi is not None:
        capped = min(hi, SIZE_CAP) if typ is int else hi
        values += [capped, hi + 1, hi * (1 + 1e-15), hi + TINIEST, 2 * hi]
    if typ is int:
        values += [1.5, "2.0", 2**63, -(2**63)]
        values = [v for v in values if not (isinstance(v, (int, float)) and typ is int
                                            and isinstance(v, int) and v > SIZE_CAP
                                            and hi is not None and v <= hi)]
    return [repr(v) if isinstance(v, float) else str(v) for v in values]


@st.composite
def set_pairs(draw) -> list[str]:
    """One to three --set KEY=VALUE pairs, each key at an edge value."""
    argv = []
    for key, f, typ in draw(st.lists(st.sampled_from(KEYS), min_size=1, max_size=3,
                                     unique_by=lambda k: k[0])):
        argv += ["--set", f"{key}={draw(st.sampled_from(edge_values(f, typ)))}"]
    return argv


def _tree(root: Path) -> set[str]:
    return {str(p.relative_to(root)) for p in root.rglob("*")}


def run_case(main, argv: list[str], root: Path, out: Path, env: dict[str, str]) -> None:
    """``main(argv)`` in ``root``: exit 0, or exit 2 and one line; nothing beside ``out``."""
    before = _tree(root)
    err = io.StringIO()
    saved = {k: os.environ.get(k) for k in env}
    os.environ.update(env)
    try:
        # an underflow to 0 (a 1e-308 noise term) is the right answer, as numpy's default
        # says; overflow, division by zero and invalid values stay errors (tests/conftest.py)
        with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()), \
                np.errstate(under="ignore"):
            try:
                code = main(argv)
            except SystemExit as stop:  # argparse's own errors
                code = stop.code
    finally:
        for k, v in saved.items():
            os.environ.pop(k) if v is None else os.environ.__setitem__(k, v)
    text = err.getvalue()
    assert "Traceback" not in text, (argv, text)
    assert code in (0, 2), (argv, code, text)
    if code == 2:
        assert text.count("\n") == 1, (argv, text)
        assert not out.exists(), argv
    added = {p for p in _tree(root) - before if not (p == out.name or p.startswith(out.name
                                                                                  + os.sep))}
    assert not added, (argv, added)
    shutil.rmtree(out, ignore_errors=True)


@pytest.fixture()
def root(monkeypatch):
    with tempfile.TemporaryDirectory() as tmp:
        monkeypatch.chdir(tmp)
        yield Path(tmp)


INTERVALS = st.sampled_from(["", "0", "1.5", "-1", "nan", "inf", "abc", "1e309", "-0"])


@settings(FUZZ, max_examples=450)
@given(algo=st.sampled_from(HEURISTICS), sets=set_pairs(), interval=INTERVALS)
def test_every_numeric_key_at_its_edges(root, algo, sets, interval):
    base = [a for k, v in TINY.items() for a in ("--set", f"{k}={v}")]
    env = {"MFAOI_PROGRESS_INTERVAL_S": interval} if interval else {}
    run_case(train_main, ["--algo", algo, *base, *sets, "--eval-episodes", "2",
                          "--out", "run"], root, root / "run", env)


SOLVE = ["--set", "num_uavs=2", "--set", "num_sensors=4", "--set", "episode_slots=4",
         "--set", "solver.n=8", "--no-figures", "--no-progress"]


@pytest.fixture(scope="module")
def solution(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("fuzz") / "mfg"
    assert solve_main([*SOLVE, "--out", str(out)]) == 0
    return out


@st.composite
def damaged_npz(draw, good: bytes, arrays: dict[str, np.ndarray]) -> bytes:
    """The solution file cut short, with bytes flipped, or with one array scaled, shifted,
    reshaped or made NaN."""
    kind = draw(st.sampled_from(["cut", "flip", "array"]))
    if kind == "cut":
        return good[:draw(st.integers(0, len(good) - 1))]
    if kind == "flip":
        data = bytearray(good)
        for _ in range(draw(st.integers(1, 8))):
            i = draw(st.integers(0, len(data) - 1))
            data[i] ^= draw(st.integers(1, 255))
        return bytes(data)
    key = draw(st.sampled_from(sorted(k for k, a in arrays.items() if a.dtype.kind == "f")))
    a = arrays[key].astype(float)
    change = draw(st.sampled_from(["scale", "shift", "nan", "drop", "tiny", "negate"]))
    with np.errstate(under="ignore"):  # the "tiny" change: subnormals are what it makes
        a = {"scale": a * 3, "shift": a + 1e3, "nan": np.full_like(a, np.nan),
             "drop": a.reshape(-1)[1:], "tiny": a * TINIEST, "negate": -a}[change]
    buf = io.BytesIO()
    np.savez(buf, **{**arrays, key: a})
    return buf.getvalue()


@settings(FUZZ, max_examples=50)
@given(data=st.data())
def test_damaged_solutions(root, solution, data):
    good = (solution / "solution.npz").read_bytes()
    with np.load(solution / "solution.npz") as d:
        arrays = {k: d[k] for k in d.files}
    folder = root / "sol"
    shutil.copytree(solution, folder, dirs_exist_ok=True)
    (folder / "solution.npz").write_bytes(data.draw(damaged_npz(good, arrays)))
    # evaluate-mfg: the reader every other one shares (load_solution), at the least cost
    run_case(compare_main, ["evaluate-mfg", "--eval-episodes", "2", "--no-progress",
                            "--solution", "sol", "--out", "run"], root, root / "run", {})


# The readers of the other files a command reads, fuzzed directly (a run per case would cost
# seconds): each either returns or raises UserInputError with one line, never another error.
def _one_line_refusal(read, *args) -> None:
    from mfg.runs.config import UserInputError

    try:
        read(*args)
    except UserInputError as exc:
        assert "\n" not in str(exc).strip(), str(exc)


JSONISH = st.recursive(st.none() | st.booleans() | st.integers(-2**70, 2**70)
                       | st.floats(allow_nan=True, allow_infinity=True) | st.text(max_size=8),
                       lambda inner: st.lists(inner, max_size=4)
                       | st.dictionaries(st.text(max_size=6), inner, max_size=4), max_leaves=8)
TOMLISH = st.one_of(st.booleans(), st.integers(-2**63, 2**63 - 1), st.text(max_size=8),
                    st.floats(allow_nan=True, allow_infinity=True),
                    st.lists(st.integers(-3, 5), max_size=4),
                    st.lists(st.sampled_from(["rstd", "greedy", "mfg", "mfhppo", "x"]),
                             max_size=4))
PLAN_KEYS = ["title", "methods", "seeds", "eval_seed", "evaluation", "name", "figures"]


@settings(FUZZ, max_examples=100)
@given(top=st.dictionaries(st.sampled_from(PLAN_KEYS), TOMLISH, max_size=6),
       scenario=st.lists(st.sampled_from(KEYS), max_size=3, unique_by=lambda k: k[0]),
       data=st.data())
def test_damaged_plans(root, top, scenario, data):
    from compare.seeds.plan import load_plan
    from mfg.runs.config import dumps_toml

    table = {"set": {}, "budget": {"eval_episodes": data.draw(st.sampled_from(
        [2, 0, -1, 2.5, "2", 10**9]))}}
    for key, f, typ in scenario:
        value = data.draw(st.sampled_from(edge_values(f, typ)))
        table["set"][key.split(".")[-1]] = value  # a plan's [set] takes scenario keys
    path = root / "plan.toml"
    path.write_text(dumps_toml({**top, **table}), encoding="utf-8")
    _one_line_refusal(load_plan, path)


@settings(FUZZ, max_examples=100)
@given(field=st.sampled_from(["seed", "train_episodes", "train_seconds", "avg_aoi",
                              "avg_aoi_mean", "curve", "method", "eval_seed", "scenario"]),
       value=JSONISH)
def test_damaged_records(root, field, value):
    import json

    from compare.seeds.cells import checked_result, provenance
    from compare.seeds.plan import load_plan

    plan_path = root / "plan.toml"
    plan_path.write_text('title = "t"\nmethods = ["rstd"]\nseeds = [0, 1]\n[set]\n'
                         "num_uavs = 2\n[budget]\neval_episodes = 2\n", encoding="utf-8")
    plan = load_plan(plan_path)
    record = {**provenance(plan, "rstd", 0), "seed": 0, "train_episodes": 0,
              "train_seconds": 0.0, "avg_aoi": [3.0, 5.0], "avg_aoi_mean": 4.0,
              "curve": [[0, 4.0]], field: value}
    path = root / "result.json"
    path.write_text(json.dumps(record), encoding="utf-8")
    _one_line_refusal(checked_result, path, plan, "rstd", 0)


@settings(FUZZ, max_examples=40)
@given(data=st.data())
def test_damaged_checkpoints(root, data):
    import torch

    from rl.checkpoint import load_checkpoint, save_checkpoint

    path = root / "checkpoint.pt"
    save_checkpoint(path, {"trainer": {"w": torch.zeros(3)}, "rows": [{"avg_aoi": 1.0}]})
    good = path.read_bytes()
    cut = data.draw(st.integers(0, len(good) - 1))
    damaged = bytearray(good[:cut] if data.draw(st.booleans()) else good)
    for _ in range(data.draw(st.integers(0, 6))):
        if damaged:
            damaged[data.draw(st.integers(0, len(damaged) - 1))] ^= data.draw(
                st.integers(1, 255))
    path.write_bytes(bytes(damaged))
    _one_line_refusal(load_checkpoint, path, ("trainer", "rows"))
