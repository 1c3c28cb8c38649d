"""Sensor layouts and UAV starts: inside the area, reproducible, the right shape of spread."""

import numpy as np
import pytest

from mfg.runs.config import UserInputError
from mfg.system.layouts import scenario_sensors, sensor_positions, uav_start_positions
from mfg.system.scenario import LAYOUTS, Scenario
from mfg.system.sensor_layouts import read_sensor_file


@pytest.mark.parametrize("layout", [name for name in LAYOUTS if name != "file"])
def test_layouts_inside_area_and_reproducible(layout):
    sc = Scenario(layout=layout, num_sensors=400)
    a = sensor_positions(sc, np.random.default_rng(3))
    b = sensor_positions(sc, np.random.default_rng(3))
    c = sensor_positions(sc, np.random.default_rng(4))
    assert a.shape == (400, 2)
    assert np.all((a >= 0) & (a <= sc.area))
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)


def test_concentration_order_normal_square_uniform():
    """Share of sensors within L/8 of the centre: normal > square > uniform (paper Fig. 5).

    Expected shares: 1 - exp(-(L/8)^2 / (2 (L/6)^2)) = 0.245 (normal), pi (L/8)^2 / (L/2)^2
    = 0.196 (square), pi / 64 = 0.049 (uniform). (By mean distance to the centre the square
    layout is the tighter one, 191 m against 209 m: see docs/model.md.)"""
    n = 20000
    share = {}
    for layout in ("normal", "square", "uniform"):
        pts = sensor_positions(Scenario(layout=layout, num_sensors=n), np.random.default_rng(0))
        share[layout] = np.mean(np.linalg.norm(pts - 500.0, axis=1) < 125.0)
    tol = 4 * np.sqrt(0.25 / n)
    assert share["normal"] == pytest.approx(1 - np.exp(-(9 / 32)), abs=tol)
    assert share["square"] == pytest.approx(np.pi / 16, abs=tol)
    assert share["uniform"] == pytest.approx(np.pi / 64, abs=tol)
    sq = sensor_positions(Scenario(layout="square", num_sensors=500), np.random.default_rng(1))
    assert np.all((sq >= 250) & (sq <= 750))


def test_scenario_sensors_depend_on_seed_only():
    np.testing.assert_array_equal(scenario_sensors(Scenario(seed=5)),
                                  scenario_sensors(Scenario(seed=5, num_uavs=3)))
    assert not np.array_equal(scenario_sensors(Scenario(seed=5)),
                              scenario_sensors(Scenario(seed=6)))


def test_depot_start_is_concentrated():
    sc = Scenario(uav_start="depot", depot_x=0.1, depot_y=0.9, depot_std=20.0)
    p = uav_start_positions(sc, 2000, np.random.default_rng(0))
    assert np.all((p >= 0) & (p <= sc.area))
    np.testing.assert_allclose(p.mean(axis=0), [100.0, 900.0], atol=2.0)


def test_file_layout(tmp_path):
    f = tmp_path / "s.csv"
    f.write_text("x,y\n10,20\n30.5,40\n\n999,0\n")
    sc = Scenario(layout="file", layout_file=str(f), num_sensors=3)
    np.testing.assert_array_equal(scenario_sensors(sc), [[10, 20], [30.5, 40], [999, 0]])
    with pytest.raises(UserInputError, match="holds 3 sensors"):
        scenario_sensors(Scenario(layout="file", layout_file=str(f), num_sensors=4))


@pytest.mark.parametrize("text, fragment", [
    ("a,b\n1,2\n", "header 'x,y'"),
    ("", "header 'x,y'"),
    ("x,y\n1,two\n", "line 2: expected two numbers"),
    ("x,y\n1,2,3\n", "line 2: expected two numbers"),
    ("x,y\n1,2\n1001,5\n", "line 3: point (1001, 5) is outside the area"),
    ("x,y\n-1,5\n", "outside the area"),
    ("x,y\n", "holds no sensor"),
])
def test_broken_sensor_files_are_rejected(tmp_path, text, fragment):
    f = tmp_path / "s.csv"
    f.write_text(text)
    with pytest.raises(UserInputError) as err:
        read_sensor_file(f, 1000.0)
    assert fragment in str(err.value) and "\n" not in str(err.value)


def test_missing_and_binary_files(tmp_path):
    with pytest.raises(UserInputError, match="does not exist"):
        read_sensor_file(tmp_path / "nope.csv", 1000.0)
    f = tmp_path / "bin.csv"
    f.write_bytes(b"\xff\xfe\x00\x01")
    with pytest.raises(UserInputError, match="cannot be read"):
        read_sensor_file(f, 1000.0)


def test_heterogeneous_sampling_rates_are_seeded_log_normal_and_leave_the_layout_alone():
    from mfg.system.layouts import sensor_sampling_rates

    base = Scenario(num_sensors=4000, sampling_rate=0.5, seed=4)
    spread = Scenario(num_sensors=4000, sampling_rate=0.5, sampling_rate_spread=0.8, seed=4)
    np.testing.assert_array_equal(sensor_sampling_rates(base), np.full(4000, 0.5))
    rates = sensor_sampling_rates(spread)
    np.testing.assert_array_equal(rates, sensor_sampling_rates(spread))  # a pure function
    assert rates.min() > 0 and abs(rates.mean() / 0.5 - 1.0) < 0.05  # mean sampling_rate
    assert np.std(np.log(rates)) == pytest.approx(0.8, rel=0.05)
    np.testing.assert_array_equal(scenario_sensors(spread), scenario_sensors(base))
    assert not np.any(sensor_sampling_rates(Scenario(num_sensors=5)))  # generate-at-will


def test_a_rate_spread_without_sampling_is_refused():
    with pytest.raises(UserInputError, match="sampling_rate_spread = 1 needs Poisson"):
        Scenario(sampling_rate_spread=1.0)


def test_a_spread_far_larger_than_the_field_is_drawn_from_the_conditioned_law():
    """cluster_std = 1e6 on 1 km (allowed): nearly every draw of N(centre, std^2) falls
    outside, so the points left after the redraws come from the same law conditioned on the
    field, drawn directly; there the conditioned law is nearly uniform."""
    sc = Scenario(layout="clustered", clusters=1, cluster_std=1e6, num_sensors=400)
    pts = sensor_positions(sc, np.random.default_rng(0))
    assert pts.shape == (400, 2) and np.all((pts >= 0.0) & (pts <= sc.area))
    assert abs(pts.mean() - sc.area / 2) < 0.05 * sc.area  # uniform: mean L/2, sd 0.29 L
    assert abs(pts.std() - sc.area / np.sqrt(12)) < 0.05 * sc.area


def test_the_direct_conditioned_draw_agrees_with_redrawing():
    """Two independent samplers of N(c, std^2 I) conditioned on the square: the same mean and
    spread per coordinate within the sampling error of 20,000 points."""
    from mfg.system.sensor_layouts import normal_inside, truncated_normal

    centres = np.tile([100.0, 700.0], (20_000, 1))
    direct = truncated_normal(np.random.default_rng(1), centres, 300.0, 1000.0)
    redrawn = normal_inside(np.random.default_rng(2), centres, 300.0, 1000.0)
    assert np.all((direct >= 0.0) & (direct <= 1000.0))
    np.testing.assert_allclose(direct.mean(axis=0), redrawn.mean(axis=0), atol=6.0)
    np.testing.assert_allclose(direct.std(axis=0), redrawn.std(axis=0), atol=6.0)
