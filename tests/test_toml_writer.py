"""issue 23, row 9: config.toml, plan.toml and the experiment copies are written by a real
TOML writer (tomli-w): a newline or another control character in a string, or a dotted key,
reads back as it was written, so ``evaluate-mfg`` and ``--resume`` read what a run wrote."""

from __future__ import annotations

import tomllib

from mfg.runs.config import dumps_toml, read_toml
from rl.cli import main as train_main

SMALL = ["--set", "num_uavs=2", "--set", "num_sensors=4", "--set", "episode_slots=4"]


def test_strings_with_control_characters_and_dotted_keys_read_back():
    data = {"layout_file": 'a\nb\t\x01c"\\d', "seed": 3, "ppo": {"x.y": 1.5, "l": (1, 2)}}
    assert tomllib.loads(dumps_toml(data)) == {**data, "ppo": {"x.y": 1.5, "l": [1, 2]}}


def test_a_layout_path_with_a_newline_gives_a_config_that_reads_back(tmp_path, capsys):
    folder = tmp_path / "odd\nname"
    folder.mkdir()
    layout = folder / "sensors.csv"
    layout.write_text("x,y\n100,100\n200,200\n300,300\n400,400\n")
    out = tmp_path / "run"
    code = train_main(["--algo", "greedy", *SMALL, "--eval-episodes", "2", "--no-progress",
                       "--set", "layout=file", "--set", f"layout_file={layout}", "--out",
                       str(out)])
    assert code == 0, capsys.readouterr().err
    assert read_toml(out / "config.toml")["layout_file"] == str(layout)
