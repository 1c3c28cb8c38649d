"""A run's own folders (issue 36, rows 4 and 10): the names a run makes beside its --out
(.NAME.training, .NAME.partial-*, .NAME.lock) are never another command's --out, so no
--overwrite can pull a running learner's checkpoint from under it; and a learner stopped
before its first checkpoint (kill -9) starts again on a plain rerun instead of advising a
--resume that then finds nothing."""

from __future__ import annotations

import pytest

from rl.cli import main as train_main
from rl.train_run import TrainOptions, resolve_fresh, start_work_dir, work_dir
from tests.test_rl_cli import TINY_PPO
from tests.tiny_runs import greedy_run, one_line_error


@pytest.mark.parametrize("name", [".x.training", ".x.partial-k3j2", ".x.lock",
                                  ".x.training.old-abcd1234"])
def test_a_runs_working_names_are_never_an_out(tmp_path, capsys, name):
    target = tmp_path / name
    target.mkdir()
    (target / "checkpoint.pt").write_bytes(b"the running learner's")
    for extra in ([], ["--overwrite"]):
        assert greedy_run(target, *extra) == 2
        one_line_error(capsys, "is a working name of the run on", str(tmp_path / "x"))
    assert (target / "checkpoint.pt").read_bytes() == b"the running learner's"
    assert greedy_run(tmp_path / ".hidden") == 0  # other hidden names stay allowed


def _args(out, *extra) -> TrainOptions:
    from rl.cli import build_parser, train_options

    args = build_parser().parse_args(["--algo", "mfhppo", *TINY_PPO, "--train-episodes", "4",
                                      "--eval-episodes", "2", "--out", str(out), *extra])
    args.preset, args.checkpoint_every = "default", 100
    return train_options(args)


def test_a_run_killed_before_its_first_checkpoint_starts_again(tmp_path, capsys):
    out = tmp_path / "run"
    start_work_dir(resolve_fresh(_args(out), out, work_dir(out)))  # what kill -9 leaves
    assert work_dir(out).is_dir() and not (work_dir(out) / "checkpoint.pt").exists()
    assert train_main(["--algo", "mfhppo", *TINY_PPO, "--train-episodes", "4", "--resume",
                       "--out", str(out), "--no-progress"]) == 2
    one_line_error(capsys, "stopped before its first checkpoint", "without --resume")
    assert train_main(["--algo", "mfhppo", *TINY_PPO, "--train-episodes", "4",
                       "--eval-episodes", "2", "--out", str(out), "--no-progress"]) == 0
    assert (out / "policy.pt").is_file() and not work_dir(out).exists()
