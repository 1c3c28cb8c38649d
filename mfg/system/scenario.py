"""The scenario both halves share (docs/model.md §1–2): area, swarm, sensors, channel, horizon.

One definition, used by the PDE solver (``mfg``) and by the simulator (``rl``), so that the two
describe the same system. Every default names its source.
"""

from __future__ import annotations

from dataclasses import dataclass

from mfg.runs.config import UserInputError, Validated, setting
from mfg.system.sensor_layouts import SENSOR_LAYOUTS

LAYOUTS = tuple(SENSOR_LAYOUTS)  # the registered sensor layouts
UAV_STARTS = ("uniform", "depot")


@dataclass(frozen=True)
class ChannelConfig(Validated):
    """Air-to-ground link (paper eqs. 2–3 with the constants it omits; docs/model.md §2)."""

    los_a: float = setting(9.61, "LoS model constant a (urban).", lo=0.0, lo_open=True,
                           source="Al-Hourani et al. 2014")
    los_b: float = setting(0.16, "LoS model constant b (urban), per degree.", lo=0.0,
                           lo_open=True, source="Al-Hourani et al. 2014")
    eta_los_db: float = setting(1.0, "Excess path loss in LoS, dB.", lo=0.0, hi=100.0,
                                source="docs/model.md §2")
    eta_nlos_db: float = setting(20.0, "Excess path loss in NLoS, dB.", lo=0.0, hi=100.0,
                                 source="docs/model.md §2")
    carrier_hz: float = setting(2e9, "Carrier frequency f_c, Hz.", lo=1e6, hi=1e12,
                                source="docs/model.md §2")
    tx_power_dbm: float = setting(20.0, "Sensor transmit power P_t, dBm.", lo=-50.0, hi=60.0,
                                  source="docs/model.md §2")
    bandwidth_hz: float = setting(1e6, "Bandwidth B, Hz.", lo=1.0, hi=1e10,
                                  source="docs/model.md §2")
    noise_psd_dbm_hz: float = setting(-174.0, "Thermal noise density, dBm/Hz.", lo=-250.0,
                                      hi=0.0, source="docs/model.md §2")
    noise_figure_db: float = setting(7.0, "Receiver noise figure, dB.", lo=0.0, hi=50.0,
                                     source="docs/model.md §2")
    threshold_db: float = setting(15.0, "Decoding SNR threshold theta, dB.", lo=-30.0, hi=60.0,
                                  source="docs/model.md §2")
    speed_penalty: float = setting(0.5, "beta in q(s) = 1 - beta (s/v_max)^2.", lo=0.0, hi=1.0,
                                   source="docs/model.md §2")


@dataclass(frozen=True)
class Scenario(Validated):
    """The system: area, UAVs, sensors, motion, horizon and the one seed of a run."""

    area: float = setting(1000.0, "Side L of the square area [0, L]^2, m.", lo=1.0, hi=1e6,
                          source="paper Table II")
    altitude: float = setting(120.0, "UAV altitude H, m.", lo=1.0, hi=1e4,
                              source="paper Table II")
    num_uavs: int = setting(30, "Number of UAVs I.", lo=1, hi=100000, source="paper Table II")
    num_sensors: int = setting(100, "Number of ground sensors J.", lo=1, hi=100000,
                               source="paper Table II")
    # From 1 cm/s: the speed penalty divides by v_max^2, which underflows to 0 below ~1e-154
    v_max: float = setting(15.0, "Maximum UAV speed, m/s.", lo=0.01, hi=1000.0,
                           source="paper Table II")
    poll_capacity: float = setting(1.0, "Polling capacity per UAV: the probability that a UAV's"
                                   " poll in a slot is made at all (1 = the paper; scaled as"
                                   " 1/I in the consistency checks).", lo=1e-6, hi=1.0,
                                   source="ours")  # from 1e-6: 1/I for I up to 10^6
    # From 1 ms: rates per slot (1/slot) overflow for a slot near the smallest float
    slot: float = setting(1.0, "Slot length Delta t, s.", lo=1e-3, hi=3600.0,
                          source="ours (docs/model.md §1)")
    episode_slots: int = setting(40, "Slots per episode.", lo=1, hi=100000,
                                 source="paper §VI")
    sigma: float = setting(1.0, "Position noise sigma, m/sqrt(s) (eq. 4 Wiener term).", lo=0.0,
                           hi=1000.0, source="ours (docs/model.md §1)")
    sampling_rate: float = setting(0.0, "Sensors sample as Poisson processes of this rate,"
                                   " 1/s (a fresh sample at t = 0); a delivery sets the AoI to"
                                   " the newest sample's age at the poll plus the slot. 0 ="
                                   " generate-at-will (every poll reads a fresh sample).",
                                   lo=0.0, hi=1e6, source="docs/model.md §3 (option)")
    sampling_rate_spread: float = setting(
        0.0, "Heterogeneous sampling (paper §I): sensor j samples at sampling_rate * exp(s z_j"
        " - s^2/2), z_j ~ N(0, 1) fixed by the seed (log-normal, mean sampling_rate); s is this"
        " spread, 0 = one rate for all sensors.", lo=0.0, hi=5.0, source="ours")
    initial_aoi_max: float = setting(40.0, "Initial AoI drawn from U[0, this], s.", lo=0.0,
                                     hi=1e6, source="ours (docs/model.md §3)")
    layout: str = setting("uniform", "Sensor layout.", choices=LAYOUTS,
                          source="paper Fig. 5 (+ clustered, file)")
    layout_file: str = setting("", "CSV of sensor coordinates (header x,y) for layout=file.",
                               source="ours")
    clusters: int = setting(4, "Gaussian-mixture components for layout=clustered.", lo=1,
                            hi=1000, source="ours")
    cluster_std: float = setting(60.0, "Std of each cluster for layout=clustered, m.", lo=0.0,
                                 lo_open=True, hi=1e6, source="ours")
    uav_start: str = setting("uniform", "UAV start distribution.", choices=UAV_STARTS,
                             source="docs/model.md §1")
    depot_x: float = setting(0.5, "Depot centre x for uav_start=depot, as a fraction of L.",
                             lo=0.0, hi=1.0, source="ours")
    depot_y: float = setting(0.5, "Depot centre y for uav_start=depot, as a fraction of L.",
                             lo=0.0, hi=1.0, source="ours")
    depot_std: float = setting(30.0, "Depot spread (std) for uav_start=depot, m.", lo=0.0,
                               lo_open=True, hi=1e6, source="ours")
    seed: int = setting(0, "The one seed of a run (sensor layout and episodes).", lo=0,
                        hi=2**63 - 1, source="ours")
    channel: ChannelConfig = setting(ChannelConfig(), "Channel model.", source="docs/model.md §2")

    def check(self) -> None:
        """Cross-field rules that one field's range cannot express."""
        if self.layout == "file" and not self.layout_file:
            raise UserInputError("layout = 'file' needs layout_file = path to a CSV with x,y")
        if self.layout_file and self.layout != "file":
            raise UserInputError(f"layout_file = {self.layout_file!r} is used only with layout ="
                                 f" 'file' (got layout = {self.layout!r}): set layout=file or"
                                 " drop layout_file")
        if self.sampling_rate_spread > 0 and self.sampling_rate == 0:
            raise UserInputError(f"sampling_rate_spread = {self.sampling_rate_spread:g} needs"
                                 " Poisson sampling: allowed only with sampling_rate > 0")

    @property
    def horizon(self) -> float:
        """Episode length T in seconds."""
        return self.episode_slots * self.slot
