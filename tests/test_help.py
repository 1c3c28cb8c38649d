"""What --help and the errors tell a newcomer (issue 24, item 4): keys listed as --set takes
them, an unknown key's message naming the tables, a description and --version on every
command, and sources a user can read."""

import argparse
import re

import pytest

from compare.certify.certificates import CertifyConfig
from compare.cli import build_parser as compare_parser
from compare.engine.cli import build_parser as sweep_parser
from mfg.cli import build_parser as solve_parser
from mfg.runs.config import describe
from mfg.solver_config import SolverConfig
from mfg.system.scenario import Scenario
from rl.cli import build_parser as train_parser
from rl.cli import main as train_main
from rl.dqn_config import DQNConfig
from rl.heuristics import HeuristicConfig
from rl.train_config import PPOConfig


def _subcommands(parser: argparse.ArgumentParser) -> dict[str, argparse.ArgumentParser]:
    (action,) = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
    return dict(action.choices)


def test_train_rl_help_lists_table_keys_with_their_prefix():
    text = train_parser().format_help()
    assert "  heuristics.namas_radius = 300.0" in text
    assert "  ppo.clip = 0.2" in text and "  madqn.double = True" in text
    assert not re.search(r"^  namas_radius = ", text, re.M)  # --set refuses the bare name
    assert "--set heuristics.KEY=VALUE" in text and "TABLE.KEY=VALUE" in text
    assert "  solver.n = " in solve_parser().format_help()


def test_unknown_key_names_the_tables_and_the_prefixed_key(tmp_path, capsys):
    assert train_main(["--algo", "greedy", "--set", "namas_radius=200",
                       "--out", str(tmp_path / "x")]) == 2
    err = capsys.readouterr().err
    assert "did you mean heuristics.namas_radius?" in err and err.count("\n") == 1
    assert train_main(["--algo", "mfhppo", "--set", "nonsense=1",
                       "--out", str(tmp_path / "x")]) == 2
    err = capsys.readouterr().err
    assert "heuristics.KEY, ppo.KEY, madqn.KEY" in err and "did you mean" not in err
    assert not (tmp_path / "x").exists()


def test_certify_help_lists_its_keys():
    text = _subcommands(compare_parser())["certify"].format_help()
    for key, _, _ in describe(CertifyConfig, "certify."):
        assert f"  {key} = " in text


def test_every_subcommand_has_a_description():
    for name, sub in _subcommands(compare_parser()).items():
        assert sub.description and len(sub.description) > 40, name


@pytest.mark.parametrize("argv", [
    ["--version"], *[[name, "--version"] for name in
                     ("evaluate-mfg", "density", "report", "seeds", "claims", "figures",
                      "certify")]])
def test_version_on_every_command(capsys, argv):
    for parser, args in ((compare_parser(), argv), (train_parser(), ["--version"]),
                         (solve_parser(), ["--version"]), (sweep_parser(), ["--version"])):
        with pytest.raises(SystemExit) as exc:
            parser.parse_args(args)
        assert exc.value.code == 0
        assert "(mfaoi " in capsys.readouterr().out


def test_sources_cite_something_a_user_can_read():
    for cls in (Scenario, SolverConfig, HeuristicConfig, PPOConfig, DQNConfig, CertifyConfig):
        for key, _, text in describe(cls):
            source = text.rsplit("Source: ", 1)[1]
            assert not re.search(r"\bissue \d+", source), (key, source)
