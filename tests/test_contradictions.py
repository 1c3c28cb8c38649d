"""Contradictory settings are refused like every other bad pair (issue 11, row 9)."""

import pytest

from mfg.cli import main as solve_main
from mfg.runs.config import UserInputError
from mfg.system.scenario import Scenario
from rl.cli import main as train_main


@pytest.mark.parametrize("layout", ["uniform", "normal", "square", "clustered"])
def test_layout_file_without_layout_file_is_refused(layout):
    with pytest.raises(UserInputError, match=f"used only with layout = 'file' .got layout ="
                                             f" '{layout}'"):
        Scenario(layout=layout, layout_file="sensors.csv")


def test_the_commands_refuse_it_with_one_line_and_write_nothing(tmp_path, capsys):
    (tmp_path / "sensors.csv").write_text("x,y\n1,2\n3,4\n")
    bad = ["--set", f"layout_file={tmp_path / 'sensors.csv'}", "--set", "layout=uniform"]
    assert solve_main([*bad, "--out", str(tmp_path / "a")]) == 2
    assert train_main(["--algo", "rstd", *bad, "--out", str(tmp_path / "b")]) == 2
    err = capsys.readouterr().err
    assert err.count("is used only with layout = 'file'") == 2 and err.count("\n") == 2
    assert sorted(p.name for p in tmp_path.iterdir()) == ["sensors.csv"]
