"""The two halves agree: swarms flying a frozen feedback field approach the PDE density like
I^(-1/2). Runtime about 9 CPU-s on the 2-core development machine."""

import numpy as np

from compare.evaluation.consistency import density_error_vs_swarm_size, fitted_slope
from mfg.fpk import solve_fpk
from mfg.solution_file import SavedSolution
from mfg.system.layouts import scenario_sensors
from mfg.system.scenario import Scenario

# 10 slots (was 20): half the flying and the PDE; measured on seeds 1-4 (n = 256, dt = 1/8 s):
# slope -0.497, -0.492, -0.517, -0.503 and bias / RMS error at I = 10000 of 0.13-0.29, wider
# margins than 20 slots' -0.479 and 0.61 (seed 1).
L, SLOTS, OMEGA = 1000.0, 10, 0.015
SC = Scenario(num_uavs=10, num_sensors=5, episode_slots=SLOTS, sigma=3.0, uav_start="depot",
              depot_x=0.3, depot_y=0.5, depot_std=80.0)


def rotation_solution(n: int, substeps: int) -> SavedSolution:
    """A rigid rotation about the centre (|v| <= 15 m/s in the area) and its PDE density from
    the depot Gaussian, solved finely (h = L/n, dt = 1/substeps s) to keep its bias small."""
    h = L / n
    c = (np.arange(n) + 0.5) * h
    X, Y = np.meshgrid(c, c, indexing="ij")
    vx, vy = -OMEGA * (Y - L / 2), OMEGA * (X - L / 2)
    m0 = np.exp(-((X - 300.0) ** 2 + (Y - 500.0) ** 2) / (2 * 80.0**2))
    m0 /= m0.sum() * h * h
    steps = SLOTS * substeps
    m = solve_fpk(m0, np.broadcast_to(vx, (steps, n, n)), np.broadcast_to(vy, (steps, n, n)),
                  length=L, sigma=SC.sigma, dt=1.0 / substeps)
    return SavedSolution(x=c, y=c, t=np.arange(SLOTS + 1.0), m=m[::substeps],
                    vx=np.broadcast_to(vx, (SLOTS, n, n)), vy=np.broadcast_to(vy, (SLOTS, n, n)),
                    aoi=np.zeros((SLOTS + 1, SC.num_sensors)), sensors=scenario_sensors(SC))


def test_density_error_falls_like_inverse_sqrt_of_swarm_size():
    # dt = 1/8 s: its final coarse masses differ from dt = 1/16 s's by 2.4e-4 in the norm below
    # (measured at 20 slots), against a sampling error of 9.3e-3 at I = 10000; half the PDE cost.
    sol = rotation_solution(n=256, substeps=8)
    np.testing.assert_allclose(sol.m.sum(axis=(1, 2)) * (L / 256) ** 2, 1.0, rtol=1e-12)
    sizes = [10, 100, 1000, 10000]
    rows = density_error_vs_swarm_size(sol, SC, sizes, nbin=4, seed=1)
    err = [r.rms_error for r in rows]
    slope = fitted_slope(sizes, err)
    assert abs(slope + 0.5) <= 0.1, (slope, rows)
    assert all(np.diff(err) < 0)
    # The PDE's discretisation bias is below the sampling error of the largest swarm.
    assert rows[-1].bias < rows[-1].rms_error
