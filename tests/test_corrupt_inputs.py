"""Corrupt files a command reads: one line naming the file and what is wrong, exit 2, nothing
written (issue 11, row 4)."""

import io
import json

import numpy as np
import pytest

from compare.cli import main as compare_main
from mfg.cli import main as solve_main
from rl.cli import main as train_main

TINY = ["--set", "num_uavs=3", "--set", "num_sensors=5", "--set", "episode_slots=4",
        "--set", "solver.n=8", "--no-figures"]


@pytest.fixture(scope="module")
def solution(tmp_path_factory):
    out = tmp_path_factory.mktemp("sol") / "mfg"
    assert solve_main([*TINY, "--out", str(out)]) == 0
    return out


def _npz_bytes(arrays):
    buf = io.BytesIO()
    np.savez_compressed(buf, **arrays)
    return buf.getvalue()


def _corruptions(solution):
    good = (solution / "solution.npz").read_bytes()
    with np.load(solution / "solution.npz") as d:
        arrays = {k: d[k] for k in d.files}
    nan = dict(arrays, m=np.where(arrays["m"] > 0, np.nan, arrays["m"]))
    inf = dict(arrays, vx=arrays["vx"] + np.inf)
    rng = np.random.default_rng(0)
    return {
        "truncated": (good[: len(good) // 2], "truncated or corrupt"),
        "nan": (_npz_bytes(nan), "array m holds NaN or infinite values"),
        "inf": (_npz_bytes(inf), "array vx holds NaN or infinite values"),
        "random bytes": (rng.bytes(4096), "not a solve-mfg .npz archive"),
        "text": (b"x,y\n1,2\n", "not a solve-mfg .npz archive"),
        "missing array": (_npz_bytes({k: v for k, v in arrays.items() if k != "aoi"}),
                          "lacks aoi"),
        "bad shapes": (_npz_bytes(dict(arrays, aoi=arrays["aoi"][:2])),
                       "inconsistent array shapes"),
    }


@pytest.mark.parametrize("command", ["evaluate-mfg", "density"])
def test_corrupt_solutions_are_one_line_naming_the_file(solution, tmp_path, capsys, command):
    for name, (data, fragment) in _corruptions(solution).items():
        bad = tmp_path / "bad"
        bad.mkdir(exist_ok=True)
        (bad / "config.toml").write_bytes((solution / "config.toml").read_bytes())
        (bad / "solution.npz").write_bytes(data)
        code = compare_main([command, "--solution", str(bad), "--out", str(tmp_path / "x"),
                             "--no-progress"])
        err = capsys.readouterr().err
        assert code == 2, (name, err)
        assert fragment in err and "solution.npz" in err and err.count("\n") == 1, (name, err)
        assert sorted(p.name for p in tmp_path.iterdir()) == ["bad"], name


def test_corrupt_config_of_a_solution(solution, tmp_path, capsys):
    bad = tmp_path / "bad"
    bad.mkdir()
    (bad / "solution.npz").write_bytes((solution / "solution.npz").read_bytes())
    (bad / "config.toml").write_bytes(b"\x00\xff[[[")
    assert compare_main(["evaluate-mfg", "--solution", str(bad), "--out",
                         str(tmp_path / "x")]) == 2
    err = capsys.readouterr().err
    assert "config.toml" in err and "not valid TOML" in err and err.count("\n") == 1


@pytest.mark.parametrize("content, fragment", [
    (b"{\"algo\": \"ppo\", ", "is not valid JSON"),
    (b"\xff\xfe\x00garbage", "is not valid JSON"),
    (json.dumps({"algo": "ppo"}).encode(), "lacks episodes, eval_episodes"),
    (b"[1, 2]", "lacks algo"),
])
def test_corrupt_run_json_on_resume(tmp_path, capsys, content, fragment):
    work = tmp_path / ".run.training"
    work.mkdir()
    (work / "checkpoint.pt").write_bytes(b"whatever")
    (work / "run.json").write_bytes(content)
    before = sorted(p.name for p in work.iterdir())
    code = train_main(["--algo", "ppo", "--resume", "--out", str(tmp_path / "run"),
                       "--no-progress"])
    err = capsys.readouterr().err
    assert code == 2 and fragment in err and "run.json" in err and err.count("\n") == 1, err
    assert sorted(p.name for p in work.iterdir()) == before
    assert sorted(p.name for p in tmp_path.iterdir()) == [".run.training"]
