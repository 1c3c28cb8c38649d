"""Channel model: the figures docs/model.md §2 quotes, recomputed here independently."""

import math

import numpy as np
import pytest

from mfg.system import channel
from mfg.system.scenario import ChannelConfig, Scenario


def independent_p_link(d: float, h: float = 120.0, theta_db: float = 15.0) -> float:
    """Scalar re-derivation in dB, written separately from mfg.system.channel."""
    phi = math.degrees(math.atan(h / d)) if d > 0 else 90.0
    p_los = 1 / (1 + 9.61 * math.exp(-0.16 * (phi - 9.61)))
    d3 = math.hypot(d, h)
    fspl = 20 * math.log10(4 * math.pi * 2e9 * d3 / 299_792_458.0)
    pl = p_los * 1.0 + (1 - p_los) * 20.0 + fspl
    snr_db = 20.0 - pl - (-174.0 + 60.0 + 7.0)
    return math.exp(-(10 ** (theta_db / 10)) / 10 ** (snr_db / 10))


@pytest.mark.parametrize("d, quoted", [(0, 1.00), (250, 0.97), (500, 0.56), (700, 0.23),
                                       (1000, 0.03)])
def test_link_probability_matches_model_md_figures(d, quoted):
    sc = Scenario()
    p = float(channel.link_probability(np.array(d), sc.altitude, sc.channel))
    assert p == pytest.approx(independent_p_link(d), rel=1e-12)
    assert p == pytest.approx(quoted, abs=0.005)


def test_threshold_10db_gives_papers_whole_field_coverage():
    sc = Scenario(channel=ChannelConfig(threshold_db=10.0))
    p = channel.link_probability(np.array([500.0, 1000 * math.sqrt(2)]), sc.altitude, sc.channel)
    assert p[0] == pytest.approx(0.83, abs=0.01)
    assert p[1] == pytest.approx(0.10, abs=0.01)


def test_compiled_closure_equals_reference_functions():
    sc = Scenario(altitude=80.0, channel=ChannelConfig(threshold_db=12.0, eta_nlos_db=23.0))
    d = np.linspace(0.0, 1500.0, 301).reshape(7, 43)
    fast = channel.make_link_probability(sc)(d)
    ref = channel.link_probability(d, sc.altitude, sc.channel)
    assert fast.shape == d.shape
    np.testing.assert_allclose(fast, ref, rtol=1e-12)


def test_link_probability_decreases_with_distance_and_los_increases_with_elevation():
    sc = Scenario()
    d = np.linspace(0.0, 1400.0, 200)
    p = channel.link_probability(d, sc.altitude, sc.channel)
    assert np.all(np.diff(p) < 0)
    los = channel.los_probability(d, sc.altitude, sc.channel)
    assert np.all(np.diff(los) < 0) and los[0] > 0.99


def test_speed_penalty_and_success_probability():
    sc = Scenario()
    s = np.array([0.0, 7.5, 15.0])
    np.testing.assert_allclose(channel.speed_factor(s, sc.v_max, sc.channel), [1.0, 0.875, 0.5])
    d = np.array([500.0, 500.0, 500.0])
    p = channel.success_probability(d, s, sc)
    np.testing.assert_allclose(p, independent_p_link(500.0) * np.array([1.0, 0.875, 0.5]))
