"""The batched simulator core (docs/model.md §3): B independent episodes of I UAVs and J sensors,
held in arrays and stepped together.

One slot, in order: move (with Gaussian position noise, reflected at the walls), poll (each UAV
polls its chosen sensor, success with c_poll p_link(d) q(s), c_poll the polling capacity), age
update (generate-at-will: A_j <- dt on a success, else A_j + dt; with Poisson sampling at
``sampling_rate``: A_j <- S_j + dt, S_j the age of the sensor's newest sample at the poll), cost
c = mean_j A_j. All
randomness comes from the ``numpy.random.Generator`` given to :meth:`SwarmCore.reset`; the draws
per slot do not depend on the actions, so two policies run with the same seed see common random
numbers.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mfg.system.channel import make_link_probability, speed_factor
from mfg.system.layouts import scenario_sensors, sensor_sampling_rates, uav_start_positions
from mfg.system.scenario import Scenario


@dataclass
class SwarmState:
    """State of B episodes. Arrays are owned by the core and updated in place."""

    pos: np.ndarray  # (B, I, 2) UAV positions, m
    aoi: np.ndarray  # (B, J) age of information per sensor, s
    t: int  # slots elapsed in the current episodes
    heading: np.ndarray  # (B, I) last heading, rad
    speed: np.ndarray  # (B, I) last speed, m/s
    sensor: np.ndarray  # (B, I) last polled sensor index (-1 before the first slot)
    sample_age: np.ndarray | None = None  # (B, J) age of each sensor's newest sample, s
    # (Poisson sampling only; None under generate-at-will)


@dataclass
class StepResult:
    """What one slot produced, per episode and per UAV."""

    cost: np.ndarray  # (B,) average AoI after the slot, s (reward is -cost)
    success: np.ndarray  # (B, I) whether each UAV's poll was delivered
    clipped: np.ndarray  # (B, I) whether each UAV's speed was clipped to [0, v_max]
    done: bool  # the episodes reached episode_slots


def reflect(x: np.ndarray, length: float) -> np.ndarray:
    """Fold coordinates into [0, length] by mirror reflection at both walls (any overshoot)."""
    y = np.mod(x, 2.0 * length)
    return np.where(y > length, 2.0 * length - y, y)


class SwarmCore:
    """B independent episodes of the scenario, stepped in lockstep with array operations."""

    def __init__(self, scenario: Scenario, batch_size: int = 1,
                 sensors: np.ndarray | None = None) -> None:
        if batch_size < 1:
            raise ValueError(f"batch_size = {batch_size} is out of range: allowed [1, inf]")
        self.scenario = scenario
        self.batch_size = batch_size
        self.sensors = scenario_sensors(scenario) if sensors is None else np.asarray(sensors)
        if self.sensors.shape != (scenario.num_sensors, 2):
            raise ValueError(
                f"sensors has shape {self.sensors.shape}, expected ({scenario.num_sensors}, 2)"
            )
        self.p_link = make_link_probability(scenario)
        self.sampling_rates = sensor_sampling_rates(scenario)  # (J,), zeros: generate-at-will
        self._rows = np.arange(batch_size)[:, None]
        self.state: SwarmState | None = None
        self.rng: np.random.Generator | None = None

    @property
    def num_uavs(self) -> int:
        """I, the UAVs of every episode."""
        return self.scenario.num_uavs

    @property
    def num_sensors(self) -> int:
        """J, the ground sensors of every episode."""
        return self.scenario.num_sensors

    def reset(self, rng: np.random.Generator) -> SwarmState:
        """Start B new episodes: UAVs from the start distribution, AoI ~ U[0, A0_max]."""
        sc, b, n = self.scenario, self.batch_size, self.scenario.num_uavs
        self.rng = rng
        pos = uav_start_positions(sc, b * n, rng).reshape(b, n, 2)
        aoi = rng.uniform(0.0, sc.initial_aoi_max, size=(b, sc.num_sensors))
        self.state = SwarmState(
            pos=pos, aoi=aoi, t=0,
            heading=np.zeros((b, n)), speed=np.zeros((b, n)),
            sensor=np.full((b, n), -1, dtype=np.int64),
            # every sensor takes a fresh sample at t = 0 (so A >= S from the start)
            sample_age=np.zeros((b, sc.num_sensors)) if sc.sampling_rate > 0 else None,
        )
        return self.state

    def step(self, heading: np.ndarray, speed: np.ndarray, sensor: np.ndarray) -> StepResult:
        """Advance all episodes one slot. ``heading``/``speed``/``sensor`` are (B, I) arrays.

        Speeds outside [0, v_max] are clipped (and reported); headings are any real angle;
        sensor indices must lie in [0, J).
        """
        st, sc, rng = self.state, self.scenario, self.rng
        if st is None or rng is None:
            raise RuntimeError("call reset() before step()")
        if st.t >= sc.episode_slots:
            raise RuntimeError("the episodes are over (episode_slots reached): call reset()")
        shape = st.pos.shape[:2]
        heading = np.asarray(heading, dtype=float)
        raw_speed = np.asarray(speed, dtype=float)
        sensor = np.asarray(sensor)
        if heading.shape != shape or raw_speed.shape != shape or sensor.shape != shape:
            raise ValueError(f"heading, speed and sensor must each have shape {shape}")
        if not (np.all(np.isfinite(heading)) and np.all(np.isfinite(raw_speed))):
            raise ValueError("heading and speed must be finite numbers")
        if not np.issubdtype(sensor.dtype, np.integer):
            raise ValueError(f"sensor indices must be integers, got dtype {sensor.dtype}")
        if sensor.min() < 0 or sensor.max() >= sc.num_sensors:
            raise ValueError(f"sensor index out of range: allowed [0, {sc.num_sensors - 1}]")

        # Draw the slot's randomness first, independent of the actions (common random numbers).
        noise = rng.standard_normal(st.pos.shape)
        uniform = rng.random(shape)
        # Poisson sampling: looking back from the slot's end, the newest event is Exp(rate)
        # old (memoryless); drawn only when sampling is on, so generate-at-will runs keep
        # their random numbers.
        newest = (rng.exponential(size=st.aoi.shape) / self.sampling_rates
                  if st.sample_age is not None else None)

        spd = np.clip(raw_speed, 0.0, sc.v_max)
        clipped = spd != raw_speed
        dt = sc.slot
        # 1. Move, with the Wiener increment, reflected at the walls (eq. 4).
        st.pos[..., 0] += spd * np.cos(heading) * dt
        st.pos[..., 1] += spd * np.sin(heading) * dt
        st.pos += (sc.sigma * np.sqrt(dt)) * noise
        st.pos[:] = reflect(st.pos, sc.area)
        # 2. Poll the chosen sensor from the new position; the poll is made at all with
        # probability poll_capacity (folded into the same uniform draw: common random numbers).
        d = np.linalg.norm(st.pos - self.sensors[sensor], axis=-1)
        p = self.p_link(d) * speed_factor(spd, sc.v_max, sc.channel) * sc.poll_capacity
        success = uniform < p
        # 3. Age: reset to dt on any successful poll of a sensor, else grow by dt.
        delivered = np.zeros(st.aoi.shape, dtype=bool)
        delivered[np.broadcast_to(self._rows, shape)[success], sensor[success]] = True
        st.aoi += dt
        if st.sample_age is None:
            st.aoi[delivered] = dt
        else:  # the newest sample at the poll, delivered at the slot's end
            st.aoi[delivered] = st.sample_age[delivered] + dt
            st.sample_age += dt
            fresh = newest < dt
            st.sample_age[fresh] = newest[fresh]
        # 4. Cost: the swarm's average AoI.
        cost = st.aoi.mean(axis=1)
        st.heading[:], st.speed[:], st.sensor[:] = heading, spd, sensor
        st.t += 1
        return StepResult(cost=cost, success=success, clipped=clipped,
                          done=st.t >= sc.episode_slots)

    # ----- observations ------------------------------------------------------------------
    @property
    def obs_dim(self) -> int:
        """Own position (2), all AoIs (J), mean field of the others' last actions (3 + J), t/T."""
        return 2 + self.num_sensors + 3 + self.num_sensors + 1

    @property
    def aoi_scale(self) -> float:
        """AoI normaliser: the largest age an episode can reach."""
        return self.scenario.initial_aoi_max + self.scenario.horizon

    def mean_field(self) -> np.ndarray:
        """(B, I, 3 + J): for each UAV, the mean over the *other* UAVs of their last action,
        as (cos heading, sin heading, speed / v_max, one-hot of the polled sensor) — the mean
        action o_i of mean-field MARL (Yang et al. 2018). Zero for a lone UAV or at t = 0."""
        st, b, n, j = self.state, self.batch_size, self.num_uavs, self.num_sensors
        moving = st.speed > 0
        cont = np.stack([np.cos(st.heading) * moving, np.sin(st.heading) * moving,
                         st.speed / self.scenario.v_max], axis=-1)  # (B, I, 3)
        onehot_sum = np.zeros((b, j))
        polled = st.sensor >= 0
        np.add.at(onehot_sum, (np.broadcast_to(self._rows, st.sensor.shape)[polled],
                               st.sensor[polled]), 1.0)
        own = np.zeros((b, n, j))
        own[np.broadcast_to(self._rows, st.sensor.shape)[polled],
            np.broadcast_to(np.arange(n), st.sensor.shape)[polled], st.sensor[polled]] = 1.0
        others = max(n - 1, 1)
        cont_mf = (cont.sum(axis=1, keepdims=True) - cont) / others
        disc_mf = (onehot_sum[:, None, :] - own) / others
        return np.concatenate([cont_mf, disc_mf], axis=-1)

    def observations(self) -> np.ndarray:
        """(B, I, obs_dim) float32 per-agent observations, every entry scaled to about [0, 1]."""
        st, sc = self.state, self.scenario
        b, n = self.batch_size, self.num_uavs
        aoi = np.broadcast_to((st.aoi / self.aoi_scale)[:, None, :], (b, n, self.num_sensors))
        tfrac = np.full((b, n, 1), st.t / sc.episode_slots)
        obs = np.concatenate([st.pos / sc.area, aoi, self.mean_field(), tfrac], axis=-1)
        return obs.astype(np.float32)

    def distances(self) -> np.ndarray:
        """(B, I, J) horizontal distances from every UAV to every sensor, m."""
        diff = self.state.pos[:, :, None, :] - self.sensors[None, None, :, :]
        return np.sqrt(np.einsum("bijk,bijk->bij", diff, diff))

    def residual_age(self) -> np.ndarray:
        """(B, J) the age a delivery would remove, a fresh array: A_j, less the newest sample's
        age S_j under Poisson sampling (a delivery leaves S_j + dt)."""
        st = self.state
        return st.aoi.copy() if st.sample_age is None else st.aoi - st.sample_age

    def global_state(self) -> np.ndarray:
        """(B, 2 I + J + 1): all positions, all AoIs and t/T, scaled like the observations."""
        st, sc = self.state, self.scenario
        return np.concatenate([
            (st.pos / sc.area).reshape(self.batch_size, -1), st.aoi / self.aoi_scale,
            np.full((self.batch_size, 1), st.t / sc.episode_slots),
        ], axis=1).astype(np.float32)
