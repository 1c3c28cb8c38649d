"""Air-to-ground channel (docs/model.md §2), vectorised over distances.

All functions take horizontal distances ``d`` in metres (any array shape) and return arrays of
the same shape. ``make_link_probability`` compiles the scenario's constants into a closure that
is cheap to call many times (simulator, PDE coupling, heuristics).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from mfg.system.scenario import ChannelConfig, Scenario

SPEED_OF_LIGHT = 299_792_458.0  # m/s


def elevation_deg(d: np.ndarray, altitude: float) -> np.ndarray:
    """Elevation angle atan(H / d) in degrees (90 degrees straight below)."""
    return np.degrees(np.arctan2(altitude, np.asarray(d, dtype=float)))


def los_probability(d: np.ndarray, altitude: float, ch: ChannelConfig) -> np.ndarray:
    """P_LoS = 1 / (1 + a exp(-b (phi - a))), phi in degrees (paper eq. 2)."""
    phi = elevation_deg(d, altitude)
    return 1.0 / (1.0 + ch.los_a * np.exp(-ch.los_b * (phi - ch.los_a)))


def path_loss_db(d: np.ndarray, altitude: float, ch: ChannelConfig) -> np.ndarray:
    """Mean path loss in dB: LoS-weighted excess loss plus free-space loss over d3 (eq. 3)."""
    d = np.asarray(d, dtype=float)
    d3 = np.sqrt(d * d + altitude * altitude)
    p_los = los_probability(d, altitude, ch)
    fspl = 20.0 * np.log10(4.0 * np.pi * ch.carrier_hz * d3 / SPEED_OF_LIGHT)
    return p_los * ch.eta_los_db + (1.0 - p_los) * ch.eta_nlos_db + fspl


def noise_dbm(ch: ChannelConfig) -> float:
    """Receiver noise power in dBm over the bandwidth, noise figure included."""
    return ch.noise_psd_dbm_hz + 10.0 * np.log10(ch.bandwidth_hz) + ch.noise_figure_db


def mean_snr_db(d: np.ndarray, altitude: float, ch: ChannelConfig) -> np.ndarray:
    return ch.tx_power_dbm - path_loss_db(d, altitude, ch) - noise_dbm(ch)


def link_probability(d: np.ndarray, altitude: float, ch: ChannelConfig) -> np.ndarray:
    """p_link(d) = exp(-theta / mean SNR): success of one poll under Rayleigh fading."""
    snr = 10.0 ** (mean_snr_db(d, altitude, ch) / 10.0)
    theta = 10.0 ** (ch.threshold_db / 10.0)
    return np.exp(-theta / snr)


def speed_factor(s: np.ndarray, v_max: float, ch: ChannelConfig) -> np.ndarray:
    """q(s) = 1 - beta (s / v_max)^2: the retransmission penalty of polling while flying fast.
    The one statement of q; the simulator (:meth:`rl.core.SwarmCore.step`) and greedy's flight
    rule call it (computed as 1 - (beta / v_max^2) s s, the simulator's rounding)."""
    s = np.asarray(s, dtype=float)
    return 1.0 - ch.speed_penalty / v_max**2 * s * s


def success_probability(d: np.ndarray, s: np.ndarray, scenario: Scenario) -> np.ndarray:
    """p(d, s) = p_link(d) q(s): one poll at horizontal distance d while flying at speed s."""
    ch = scenario.channel
    return link_probability(d, scenario.altitude, ch) * speed_factor(s, scenario.v_max, ch)


def make_link_probability(scenario: Scenario) -> Callable[[np.ndarray], np.ndarray]:
    """Closure d -> p_link(d) with the scenario's constants folded in (no config lookups)."""
    ch, h = scenario.channel, scenario.altitude
    a, b = ch.los_a, ch.los_b
    theta_lin = 10.0 ** (ch.threshold_db / 10.0)
    # SNR_lin = 10^((P_t - noise - PL)/10); PL = eta_N + P_LoS (eta_L - eta_N) + 20 log10(k d3)
    # so theta / SNR_lin = theta * 10^((noise - P_t + eta_N)/10) * 10^(P_LoS dEta/10) * (k d3)^2.
    base = theta_lin * 10.0 ** ((noise_dbm(ch) - ch.tx_power_dbm + ch.eta_nlos_db) / 10.0)
    d_eta = (ch.eta_los_db - ch.eta_nlos_db) / 10.0 * np.log(10.0)
    k = 4.0 * np.pi * ch.carrier_hz / SPEED_OF_LIGHT

    def p_link(d: np.ndarray) -> np.ndarray:
        d = np.asarray(d, dtype=float)
        d3sq = d * d + h * h
        phi = np.degrees(np.arctan2(h, d))
        p_los = 1.0 / (1.0 + a * np.exp(-b * (phi - a)))
        return np.exp(-base * np.exp(p_los * d_eta) * (k * k) * d3sq)

    return p_link
