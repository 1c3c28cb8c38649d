"""Every command's parser, walked (issue 37): no abbreviated options, --no-progress on every
command and subcommand (and obeyed), help without reStructuredText markup, and one metavar
per option across the commands."""

import argparse

import pytest

from compare.cli import build_parser as compare_parser
from compare.engine.cli import build_parser as sweep_parser
from compare.evaluation.simulations_cli import _parser as simulations_parser
from mfg.cli import build_parser as solve_parser
from mfg.cli import main as solve_main
from mfg.runs.commandline import plain_text
from rl.cli import build_parser as train_parser
from rl.cli import main as train_main


def _walk(name: str, parser: argparse.ArgumentParser):
    yield name, parser
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for sub_name, sub in action.choices.items():
                yield from _walk(f"{name} {sub_name}", sub)


def every_parser() -> list[tuple[str, argparse.ArgumentParser]]:
    """(command, parser) of every command and subcommand a user can call."""
    roots = [("solve-mfg", solve_parser()), ("train-rl", train_parser()),
             ("mfaoi-compare", compare_parser()), ("mfaoi-sweep", sweep_parser()),
             ("compare.simulations", simulations_parser())]
    return [pair for name, parser in roots for pair in _walk(name, parser)]


PARSERS = every_parser()
IDS = [name for name, _ in PARSERS]


def test_the_walk_finds_every_subcommand():
    assert {"mfaoi-compare seeds", "mfaoi-compare certify", "mfaoi-compare report",
            "mfaoi-compare claims", "mfaoi-compare figures", "mfaoi-compare density",
            "mfaoi-compare evaluate-mfg"} <= set(IDS)


@pytest.mark.parametrize(("name", "parser"), PARSERS, ids=IDS)
def test_no_abbreviations_and_no_progress_everywhere(name, parser):
    assert parser.allow_abbrev is False, name
    assert "--no-progress" in parser._option_string_actions, name


@pytest.mark.parametrize(("name", "parser"), PARSERS, ids=IDS)
def test_help_has_no_markup(name, parser):
    text = parser.format_help()
    assert "`" not in text, (name, text[text.index("`") - 80:text.index("`") + 80])
    assert ":mod:" not in text and ":func:" not in text, name


def test_plain_text_strips_roles_and_literals():
    assert plain_text("see :mod:`compare.seeds.cli` and ``--set x=1`` or `y`") == (
        "see compare.seeds.cli and --set x=1 or y")


def _shown_metavar(action: argparse.Action) -> str | None:
    if action.nargs == 0 or action.choices is not None or not action.option_strings:
        return None
    if (action.help or "").startswith("deprecated name of"):  # shows its new name's
        return None
    return action.metavar if isinstance(action.metavar, str) else action.dest.upper()


def test_one_metavar_per_option_across_commands():
    seen: dict[str, dict[str, str]] = {}
    for name, parser in PARSERS:
        for action in parser._actions:
            metavar = _shown_metavar(action)
            if metavar is not None:
                for option in action.option_strings:
                    seen.setdefault(option, {})[name] = metavar
    mixed = {o: by for o, by in seen.items() if len(set(by.values())) > 1}
    assert not mixed, mixed


def test_a_prefix_of_an_option_is_refused_naming_it(tmp_path, capsys):
    with pytest.raises(SystemExit) as stop:
        train_main(["--algo", "greedy", "--train-episode", "10", "--out", str(tmp_path / "x")])
    err = capsys.readouterr().err
    assert stop.value.code == 2 and err.count("\n") == 1 and "--train-episode" in err
    assert not (tmp_path / "x").exists()


def test_no_progress_prints_no_progress_line(tmp_path, capsys, monkeypatch):
    monkeypatch.setenv("MFAOI_PROGRESS_INTERVAL_S", "0")  # every update would print a line
    sets = ["--set", "solver.n=8", "--set", "num_sensors=3", "--set", "episode_slots=4",
            "--set", "solver.max_iter=2"]
    assert solve_main([*sets, "--no-figures", "--out", str(tmp_path / "a")]) == 0
    assert "solve-mfg: nash" in capsys.readouterr().err  # the lines it would print
    assert solve_main([*sets, "--no-figures", "--no-progress",
                       "--out", str(tmp_path / "b")]) == 0
    assert "solve-mfg: nash" not in capsys.readouterr().err


@pytest.mark.parametrize("value", ["abc", "nan", "-1", "inf", ""])
def test_a_bad_progress_interval_is_refused_naming_the_variable(tmp_path, capsys, monkeypatch,
                                                                 value):
    monkeypatch.setenv("MFAOI_PROGRESS_INTERVAL_S", value)
    assert train_main(["--algo", "greedy", "--out", str(tmp_path / "x")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "MFAOI_PROGRESS_INTERVAL_S" in err and value in err
    assert not (tmp_path / "x").exists()
