"""Age dynamics of the J sensors under a UAV density, with the continuum polling rule
(docs/model.md §4), and its adjoint (the marginal social cost of polling density).

- polling: a UAV at x polls sensor j with probability pi_j(x) = a_j p_ij / sum_l a_l p_il,
  p_ij = p_link(|x_i - y_j|) (or, with temperature tau, the softmax of log(a_j p_ij) / tau);
- refresh rate: kappa_j = (c I/slot) sum_i h^2 rho_i p_ij pi_ij, with the *polling density*
  rho = m q(|v|) (the speed penalty of docs/model.md §2 folded into the density) and the polling
  capacity c = ``poll_capacity`` (the probability that a UAV's poll in a slot is made at all;
  1 in the paper);
- ages: da_j/dt = 1 - kappa_j a_j (docs/model.md §4 gives this ODE, not its discretisation), stepped
  with kappa frozen over the step as

      a <- e^{-kappa dt} a + dt,

  the *slot-consistent* step: with dt = slot it is exactly the expectation of the simulator's
  recurrence (docs/model.md §3: A <- dt if refreshed in the slot, w.p. 1 - e^{-kappa dt}, else
  A + dt). It is first-order consistent with the ODE, positive and stable for any dt. The
  exact exponential integrator a e^{-kappa dt} + (1 - e^{-kappa dt}) / kappa, used before, is
  also consistent, but settles ~dt/2 below the slotted simulator's mean age (1/kappa against
  dt / (1 - e^{-kappa dt}) ~ 1/kappa + dt/2), a gap that does not vanish with the swarm size;
- polling gain of a UAV at x_i: g_i = c sum_j pi_ij p_ij a_j = c sum_j a_j^2 p_ij^2 / sum_l
  a_l p_il: its poll is made with probability c, so it removes that much less age (the Nash
  coupling of :mod:`mfg.nash` takes g from :meth:`AgeModel.gains`, capacity included).
- Poisson sampling (docs/model.md §3's option, ``sampling_rate`` lambda > 0): a sensor samples at
  the events of a Poisson process (a fresh sample at t = 0), and a delivery sets its age to the
  age, at the poll, of its newest sample plus the slot the transmission takes. The expected
  age of the newest sample is deterministic, s(t) = (1 - e^{-lambda t}) / lambda (stepped
  exactly: s <- e^{-lambda dt} s + (1 - e^{-lambda dt}) / lambda), independent of the polls,
  so the step becomes a <- e^{-kappa dt} (a - s) + s + dt and a poll removes a - s of age,
  not a: the gains use a - s. lambda = 0 is generate-at-will (s = 0, the step above). The
  rates may differ by sensor (``sampling_rate_spread``; s is then one curve per sensor).

Ages change at slot ends only, as in the simulator. With several PDE steps per slot
(``steps_per_slot`` S > 1) the ages of a slot's steps are those at its start, the polls of its
S steps add up to the slot's exposure x = sum_k kappa^k dt, and the slot's step is
a <- e^{-x} (a - s) + s + slot. So the PDE's ages do not depend on S except through the
transport (a per-step age step would sit about (slot - dt)/2 below the simulator's). With
S = 1 this is the step above. The social cost counts the ages at the slot ends, the times the
simulator scores (:meth:`AgeModel.aoi_integral`).

Step k uses the ages a^k (which depend on rho before step k's slot) and the slot ending at
step k + 1 produces a^{k+1}.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mfg.grid import Grid
from mfg.system.channel import make_link_probability
from mfg.system.layouts import sensor_sampling_rates
from mfg.system.scenario import Scenario


def age_step(a, kappa, dt: float, exp=np.exp, sample_age=0.0):
    """One age step a <- e^{-kappa dt} (a - s) + s + dt, s the expected age of the newest
    sample (0 under generate-at-will; module docstring). ``exp`` lets a symbolic caller
    (CasADi's ``ca.exp``) build the same step."""
    return exp(-kappa * dt) * (a - sample_age) + sample_age + dt


def _slot_step(a: np.ndarray, exposure: np.ndarray, slot: float,
               sample_age: float = 0.0) -> tuple[np.ndarray, ...]:
    """A slot's step a <- e^{-x} (a - s) + s + slot for the exposure x = sum kappa dt, and its
    partial derivatives (dPhi/da, dPhi/dx)."""
    with np.errstate(under="ignore"):  # a sensor refreshed at a huge rate: e^{-x} is 0
        e = np.exp(-exposure)
        return e * (a - sample_age) + sample_age + slot, e, -(a - sample_age) * e


def sample_ages(steps: int, dt: float, rate) -> np.ndarray:
    """(steps + 1,) + shape(rate): expected age of a sensor's newest sample at t = k dt under
    Poisson sampling at ``rate`` (a number or one per sensor) with a fresh sample at t = 0;
    zero where the rate is 0 (generate-at-will)."""
    rate = np.asarray(rate, dtype=float)
    s = np.zeros((steps + 1,) + rate.shape)
    on = rate > 0
    if np.any(on):
        r = np.where(on, rate, 1.0)
        decay = np.exp(-r * dt)
        for k in range(steps):
            s[k + 1] = np.where(on, decay * s[k] + (1.0 - decay) / r, 0.0)
    return s


@dataclass(frozen=True)
class AgeModel:
    """Sensors, link probabilities on the grid cells, and the constants of the age ODE.

    Polling weights w_ij = (a_j p_ij)^(1/tau) (tau = 1: docs/model.md's proportional rule; tau -> 0:
    max-weight), written as Q_ij b_j with Q = p^(1/tau), b = a^(1/tau), so that
    den_i = (Q b)_i, kappa_j = C b_j (R^T (rho/den))_j and g_i = (R (b a))_i / den_i with
    R = p Q (= p^2 at tau = 1)."""

    grid: Grid
    sensors: np.ndarray  # (J, 2)
    P: np.ndarray  # (N, J) p_link from every cell centre to every sensor
    num_uavs: int
    slot: float
    tau: float = 1.0
    poll_capacity: float = 1.0  # probability that a UAV's poll in a slot is made at all
    sampling_rate: float | np.ndarray = 0.0  # Poisson sampling rate(s), 1/s, scalar or (J,)
    # (0: generate-at-will)
    steps_per_slot: int = 1  # PDE steps per slot (ages change at slot ends only)
    Q: np.ndarray = None  # (N, J) p^(1/tau)
    RT: np.ndarray = None  # (J, N) contiguous (p Q)^T: the hot matrix-vector products

    def __post_init__(self) -> None:
        Q = self.P if self.tau == 1.0 else self.P ** (1.0 / self.tau)
        object.__setattr__(self, "Q", Q)
        object.__setattr__(self, "RT", np.ascontiguousarray((self.P * Q).T))

    @property
    def num_sensors(self) -> int:
        return self.sensors.shape[0]

    @property
    def rate_constant(self) -> float:
        """c I h^2 / slot: a UAV polls once per slot, that poll is made with probability c (the
        polling capacity); h^2 turns a density into a mass."""
        return self.poll_capacity * self.num_uavs * self.grid.h**2 / self.slot

    def _b(self, a: np.ndarray) -> np.ndarray:
        return a if self.tau == 1.0 else a ** (1.0 / self.tau)

    def polling_gain(self, a: np.ndarray) -> np.ndarray:
        """g_i = c sum_j pi_ij p_ij a_j for ages a (J,): (N,)."""
        b = self._b(a)
        return self.poll_capacity * ((b * a) @ self.RT) / (self.Q @ b)

    def refresh_rate(self, rho: np.ndarray, a: np.ndarray) -> np.ndarray:
        """kappa_j for a polling density rho (N,) and ages a (J,)."""
        b = self._b(a)
        return self.rate_constant * b * (self.RT @ (rho / (self.Q @ b)))

    def _slots(self, steps: int, dt: float) -> tuple[int, int]:
        """(slots, S) for ``steps`` PDE steps of length dt."""
        S = self.steps_per_slot
        if steps % S or abs(dt * S - self.slot) > 1e-9 * self.slot:
            raise ValueError(f"{steps} steps of {dt:g} s are not whole slots of {S} steps of"
                             f" {self.slot:g} s")
        return steps // S, S

    def _sample_ages_per_step(self, steps: int, dt: float) -> np.ndarray:
        """(steps + 1,) newest-sample age at the start of each step's slot."""
        slots, S = self._slots(steps, dt)
        s = sample_ages(slots, self.slot, self.sampling_rate)
        return np.concatenate([np.repeat(s[:-1], S, axis=0), s[-1:]])

    def forward(self, rho: np.ndarray, a0: np.ndarray, dt: float) -> np.ndarray:
        """Ages (K+1, J) under polling densities rho (K, N): constant within a slot, stepped
        at its end by the slot's exposure (module docstring)."""
        K = rho.shape[0]
        slots, S = self._slots(K, dt)
        a = np.empty((K + 1, a0.shape[0]))
        a[0] = a0
        s = sample_ages(slots, self.slot, self.sampling_rate)
        for slot in range(slots):
            k0 = slot * S
            exposure = sum(self.refresh_rate(rho[k], a[k0]) for k in range(k0, k0 + S)) * dt
            a[k0 + 1:k0 + S] = a[k0]
            a[k0 + S] = _slot_step(a[k0], exposure, self.slot, s[slot])[0]
        return a

    def sensor_ages(self, a: np.ndarray) -> np.ndarray:
        """(..., J) each sensor's expected age: ``a`` itself (one age per sensor)."""
        return a

    def ages_and_gains(self, rho: np.ndarray, a0: np.ndarray, dt: float
                       ) -> tuple[np.ndarray, np.ndarray]:
        """(ages (K+1, J), gains (K, N)) under polling densities rho (K, N): the Nash
        coupling's two inputs (:meth:`forward`, then :meth:`gains`)."""
        a = self.forward(rho, a0, dt)
        return a, self.gains(a, dt)

    def aoi_integral(self, a: np.ndarray) -> float:
        """slot x sum over slot ends of the mean age: what the simulator's score sums."""
        return self.slot * float(np.sum(a[self.steps_per_slot::self.steps_per_slot].mean(axis=1)))

    def gains(self, a: np.ndarray, dt: float) -> np.ndarray:
        """Polling gains g^k for k = 0..K-1 from ages (K+1, J) of steps dt: (K, N), the
        capacity c included (a UAV's poll is made, and removes age, with probability c) and,
        under Poisson sampling, the newest sample's age s^k subtracted (a poll removes a - s)."""
        b = self._b(a[:-1])
        s = self._sample_ages_per_step(a.shape[0] - 1, dt)[:-1]
        s = s if s.ndim == 2 else s[:, None]  # (K, J) or (K, 1)
        return self.poll_capacity * ((b * (a[:-1] - s)) @ self.RT) / (b @ self.Q.T)

    def adjoint(self, rho: np.ndarray, a: np.ndarray, dt: float) -> np.ndarray:
        """G^k_i = dS/drho^k_i for S = :meth:`aoi_integral` (the AoI part of the social cost,
        paper eq. 14), by the discrete adjoint of :meth:`forward`: (K, N), G <= 0."""
        K, J = rho.shape[0], a.shape[1]
        slots, S = self._slots(K, dt)
        Q, RT, C = self.Q, self.RT, self.rate_constant
        G = np.empty_like(rho)
        sample = sample_ages(slots, self.slot, self.sampling_rate)
        lam = np.full(J, self.slot / J)  # dS/da at the last slot's end
        for slot in range(slots - 1, -1, -1):
            k0 = slot * S
            base = a[k0]
            b = self._b(base)
            den = Q @ b
            kappas = [(k, RT @ (rho[k] / den)) for k in range(k0, k0 + S)]  # (k, s_k)
            exposure = sum(C * b * sk for _, sk in kappas) * dt
            _, dphi_da, dphi_dx = _slot_step(base, exposure, self.slot, sample[slot])
            mu = lam * dphi_dx * dt  # dS/dkappa^k, the same for every step of the slot
            t = (mu * b) @ RT  # (N,)
            dS_db = np.zeros(J)
            for k, sk in kappas:
                G[k] = C * t / den
                # dS/db through kappa^k (both factors of kappa_j = C b_j s_j(b))
                dS_db += C * mu * sk - C * (Q.T @ (rho[k] * t / (den * den)))
            db_da = 1.0 if self.tau == 1.0 else b / (self.tau * base)
            lam = lam * dphi_da + dS_db * db_da
            if slot >= 1:
                lam = lam + self.slot / J
        return G


def make_age_model(scenario: Scenario, grid: Grid, sensors: np.ndarray,
                   tau: float = 1.0, steps_per_slot: int = 1) -> AgeModel:
    """Link probabilities from every cell to every sensor, computed once."""
    p_link = make_link_probability(scenario)
    d = np.linalg.norm(grid.points[:, None, :] - sensors[None, :, :], axis=2)
    return AgeModel(grid, np.asarray(sensors, dtype=float), p_link(d), scenario.num_uavs,
                    scenario.slot, tau, scenario.poll_capacity, sensor_sampling_rates(scenario),
                    steps_per_slot)
