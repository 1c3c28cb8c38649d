"""One vocabulary across the commands (issue 24, item 6): the renamed options, the old names
still working for one release with a warning, and heuristic runs refusing learner options."""

import pytest

from compare.cli import build_parser as compare_parser
from compare.engine.cells import same_commands
from rl.cli import build_parser as train_parser


@pytest.mark.parametrize("parser, argv, dest, new", [
    (train_parser, ["--algo", "mfhppo", "--out", "x", "--episodes", "7"], "train_episodes",
     "--train-episodes"),
    (compare_parser, ["density", "--solution", "s", "--out", "x", "--episodes", "7"],
     "eval_episodes", "--eval-episodes"),
    (compare_parser, ["report", "--seeds", "7"], "num_seeds", "--num-seeds"),
    (compare_parser, ["seeds", "plan.toml", "--out", "x", "--seeds", "7"], "num_seeds",
     "--num-seeds"),
])
def test_old_names_still_work_with_a_deprecation_warning(capsys, parser, argv, dest, new):
    args = parser().parse_args(argv)
    assert getattr(args, dest) == 7
    err = capsys.readouterr().err
    old = argv[-2]
    assert f"warning: {old} is deprecated" in err and f"use {new}" in err
    assert err.count("\n") == 1
    renamed = [new if a == old else a for a in argv]
    assert getattr(parser().parse_args(renamed), dest) == 7
    assert capsys.readouterr().err == ""


def test_a_cell_finished_under_the_old_name_is_kept():
    new = [("py", "-m", "rl.cli", "--algo", "mfhppo", "--train-episodes", "3")]
    old = [["py", "-m", "rl.cli", "--algo", "mfhppo", "--episodes", "3"]]
    assert same_commands(old, new) and same_commands([list(new[0])], new)
    assert not same_commands([["py", "-m", "rl.cli", "--algo", "mfhppo", "--episodes", "4"]],
                             new)


def test_a_cell_finished_before_its_record_command_is_kept():
    """Only the last, record-writing command may be missing (the pages list the cell without a
    record); a missing run command is another cell."""
    run = ("py", "-m", "rl.cli", "--algo", "mfhppo", "--train-episodes", "3")
    record = ("py", "-m", "compare.simulations", "trajectory", "--cell", "{cell}")
    assert same_commands([list(run)], [run, record])
    assert same_commands([["py", "-m", "rl.cli", "--algo", "mfhppo", "--episodes", "3"]],
                         [run, record])
    assert not same_commands([list(record)], [run, record])
    assert not same_commands([], [run, record])
    assert not same_commands([list(run)], [run, run])  # only a record command may be missing


def test_workers_default_to_one_everywhere():
    from compare.engine.cli import build_parser as sweep_parser

    assert compare_parser().parse_args(["report"]).workers == 1
    assert compare_parser().parse_args(["seeds", "p.toml", "--out", "x"]).workers == 1
    assert sweep_parser().parse_args(["e.toml", "--out", "x"]).workers == 1


def test_the_sweep_takes_the_first_n_seeds_too(tmp_path, capsys):
    from compare.engine.cli import parse_options
    from mfg.runs.commandline import run_command

    exp = tmp_path / "e.toml"
    exp.write_text('title = "t"\nfigure = "aoi_vs"\nx = "num_uavs"\nmethods = ["rstd"]\n'
                   "seeds = [4, 5, 6]\n[grid]\nnum_uavs = [2]\n")
    assert parse_options([str(exp), "--out", "x", "--num-seeds", "2"]).seeds == (4, 5)
    assert parse_options([str(exp), "--out", "x", "--seeds", "0,9"]).seeds == (0, 9)
    for bad, fragment in ((["--num-seeds", "4"], "allowed [1, 3]"),
                          (["--num-seeds", "1", "--seeds", "0"], "give one")):
        assert run_command(parse_options, "mfaoi-sweep", [str(exp), "--out", "x", *bad]) == 2
        assert fragment in capsys.readouterr().err
