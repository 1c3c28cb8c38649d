"""``mfaoi-compare evaluate-sharded``: shards of an evaluation, here or over Ray, give the
numbers of one evaluate() call (rl/shards.py, compare/evaluation/shard_eval.py)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from compare.cli import main
from compare.evaluation.shard_eval import run_shards
from mfg.system.scenario import Scenario
from rl.evaluate import evaluate
from rl.heuristics import HeuristicConfig
from rl.methods import make_heuristic
from rl.shards import evaluate_batches, join, shard_ranges

SMALL = Scenario(num_uavs=4, num_sensors=25, episode_slots=12)


@pytest.mark.parametrize("algo", ["matching", "greedy", "namas", "circular"])
def test_shards_join_into_the_one_call_evaluation(algo):
    """Every episode's cost curve and initial ages, whatever the cut (here 7 episodes in
    batches of 2, three shards), as evaluate() gives them in one call."""
    ref = evaluate(make_heuristic(algo), SMALL, 7, 3, batch_size=2)
    parts = [evaluate_batches(make_heuristic(algo), SMALL, 7, 3, a, b, batch_size=2)
             for a, b in shard_ranges(7, 2, 3)]
    assert len(parts) == 3
    joined = join(parts)
    assert np.array_equal(joined.costs, ref.costs)
    assert np.array_equal(joined.initial_aoi, ref.initial_aoi)


def test_ray_shards_equal_local(tmp_path):
    """The command over a local Ray instance writes the summary of train-rl's one-call
    evaluation (the same batch size), and run_shards over Ray returns its every episode."""
    ray = pytest.importorskip("ray", reason="Ray is not installed (pip install -e '.[ray]')")
    ref = evaluate(make_heuristic("matching"), SMALL, 4, 0, batch_size=1)
    ray.init(num_cpus=2, include_dashboard=False)
    try:
        res = run_shards("matching", SMALL, HeuristicConfig(), 4, 1, 2, backend="ray")
        out = tmp_path / "run"
        assert main(["evaluate-sharded", "--algo", "matching", "--eval-episodes", "4",
                     "--batch-size", "1", "--backend", "ray", "--out", str(out),
                     "--set", "num_uavs=4", "--set", "num_sensors=25",
                     "--set", "episode_slots=12"]) == 0
    finally:
        ray.shutdown()
    assert np.array_equal(res.costs, ref.costs)
    summary = json.loads((out / "summary.json").read_text())
    assert summary["avg_aoi_mean"] == pytest.approx(ref.mean, rel=0, abs=1e-12)
    assert summary["shards"] == 2 and summary["backend"] == "ray"


def test_bad_shard_options_are_one_line_errors(tmp_path, capsys):
    """Out-of-range counts and a Ray address without Ray: exit 2, nothing written."""
    for extra, message in ((["--batch-size", "0"], "--batch-size = 0"),
                           (["--shards", "0"], "--shards = 0"),
                           (["--ray-address", "auto"], "--ray-address needs --backend ray")):
        out = tmp_path / "x"
        assert main(["evaluate-sharded", "--algo", "matching", "--out", str(out), *extra]) == 2
        assert message in capsys.readouterr().err
        assert not out.exists()
