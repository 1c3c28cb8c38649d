"""Config machinery: TOML + overrides, validation with one-line errors, round trip."""

import dataclasses

import pytest

from mfg.runs.config import (
    UserInputError,
    describe,
    dumps_toml,
    load,
    load_with_sections,
    parse_overrides,
)
from mfg.system.scenario import ChannelConfig, Scenario
from rl.heuristics import HeuristicConfig


def test_defaults_match_model_md():
    sc = Scenario()
    assert (sc.area, sc.altitude, sc.num_uavs, sc.num_sensors) == (1000.0, 120.0, 30, 100)
    assert (sc.v_max, sc.slot, sc.episode_slots, sc.sigma) == (15.0, 1.0, 40, 1.0)
    ch = sc.channel
    assert (ch.los_a, ch.los_b, ch.eta_los_db, ch.eta_nlos_db) == (9.61, 0.16, 1.0, 20.0)
    assert (ch.carrier_hz, ch.tx_power_dbm, ch.threshold_db, ch.speed_penalty) == (
        2e9, 20.0, 15.0, 0.5)


def test_every_field_documents_its_source():
    for key, _default, text in describe(Scenario):
        assert "Source:" in text and "Allowed:" in text, key


def test_toml_then_overrides(tmp_path):
    f = tmp_path / "s.toml"
    f.write_text('num_uavs = 20\nlayout = "normal"\n[channel]\nthreshold_db = 10.0\n')
    sc = load(Scenario, f, ["num_uavs=5", "channel.speed_penalty=0.25"])
    assert sc.num_uavs == 5 and sc.layout == "normal"
    assert sc.channel == ChannelConfig(threshold_db=10.0, speed_penalty=0.25)


@pytest.mark.parametrize("override, fragment", [
    ("num_uavs=0", "num_uavs = 0 is out of range: allowed [1, 100000]"),
    ("v_max=0", "v_max = 0.0 is out of range: allowed [0.01, 1000]"),
    ("num_uavs=2.5", "num_uavs = '2.5' is not a valid int"),
    ("layout=hexagonal", "layout = 'hexagonal' is not allowed: expected one of uniform"),
    ("channel.threshold_db=nan", "channel.threshold_db = nan is out of range"),
    ("bogus=1", "unknown config key 'bogus'"),
    ("channel.bogus=1", "unknown config key 'channel.bogus'"),
    ("layout=file", "layout = 'file' needs layout_file"),
    ("depot_x=2", "depot_x = 2.0 is out of range: allowed [0, 1]"),
])
def test_bad_values_name_the_field_and_range(override, fragment):
    with pytest.raises(UserInputError) as err:
        load(Scenario, None, [override])
    assert fragment in str(err.value)
    assert "\n" not in str(err.value)


def test_construction_in_code_is_validated_too():
    with pytest.raises(UserInputError, match="num_sensors"):
        Scenario(num_sensors=-1)
    with pytest.raises(UserInputError, match="speed_penalty"):
        dataclasses.replace(ChannelConfig(), speed_penalty=2.0)


def test_malformed_override_and_files(tmp_path):
    with pytest.raises(UserInputError, match="key=value"):
        parse_overrides(["num_uavs"])
    with pytest.raises(UserInputError, match="does not exist"):
        load(Scenario, tmp_path / "missing.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text("num_uavs = = 3\n")
    with pytest.raises(UserInputError, match="not valid TOML"):
        load(Scenario, bad)


def test_resolved_toml_round_trips(tmp_path):
    sc, parts = load_with_sections(Scenario, {"heuristics": HeuristicConfig}, None,
                                   ["num_uavs=7", "heuristics.namas_radius=123.5",
                                    "channel.threshold_db=12"])
    text = dumps_toml({**dataclasses.asdict(sc),
                       "heuristics": dataclasses.asdict(parts["heuristics"])})
    f = tmp_path / "resolved.toml"
    f.write_text(text)
    sc2, parts2 = load_with_sections(Scenario, {"heuristics": HeuristicConfig}, f)
    assert sc2 == sc and parts2 == parts
    assert parts2["heuristics"].namas_radius == 123.5
