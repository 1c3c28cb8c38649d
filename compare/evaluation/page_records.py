"""The simulations a report page draws, run as the last steps of a cell (so they are
resumable, parallel and cached like the rest of the cell: :func:`compare.engine.cell_runs.
cell_steps` appends them, calling :func:`write_record`), each writing one record into the
cell's ``records/`` folder; the renderers of :mod:`compare.pages.figures` only read these
records.

Records (arrays in ``.npz``, rows in ``.json``)::

    records/trajectory.npz    one seeded episode of the cell's controller: path (T+1, I, 2),
                              sensors (J, 2), area                            (Fig. 5)
    records/positions.npz     every UAV's position in DENSITY_EPISODES seeded episodes, per slot:
                              positions (T+1, K, I, 2)                        (density page)
    records/floor.npz         mfg cells: the W1 per slot between the PDE density and a histogram
                              of as many samples of it as the positions hold  (density page)
    records/consistency.json  mfg cells: the density error per swarm size and the AoI gap
                              (``null`` with why when poll_capacity != 1)      (consistency page)

The command is ``python -m compare.simulations RECORD --cell DIR --method NAME [...]``
(:mod:`compare.evaluation.simulations_cli`); the cell
folder already holds what its earlier commands wrote (``run/``, for mfg ``solution/``).
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path
from typing import Any

import numpy as np

from mfg.runs.results import write_text

PROG = "compare.simulations"
RECORDS_DIR = "records"
TRAJECTORY = "trajectory.npz"
POSITIONS = "positions.npz"
FLOOR = "floor.npz"
CONSISTENCY = "consistency.json"
DENSITY_EPISODES = 50  # seeded episodes binned into the simulated density
SWARM_SIZES = (10, 100, 1000, 10000)  # the density-error check's swarm sizes
AGENTS_PER_SIZE = 100_000  # UAVs flown per swarm size (in swarms of that size), at most
# ... and AGENTS_PER_EPISODE per evaluation episode of the budget: every budget from 20
# episodes on flies the full AGENTS_PER_SIZE, the report's tiny one (4 episodes) a fifth
AGENTS_PER_EPISODE = 5_000
COARSE_BINS = 4  # the density-error check compares masses on COARSE_BINS x COARSE_BINS cells
MAX_GAP_UAVS = 100_000  # the AoI-gap check's largest swarm


def cell_configs(cell: Path):
    """The scenario of a heuristic or mfg cell's run, and its [heuristics] and [solver]
    configs (from ``run/config.toml``)."""
    from mfg.runs.config import load_with_sections
    from mfg.solver_config import SolverConfig
    from mfg.system.scenario import Scenario
    from rl.heuristics import HeuristicConfig

    return load_with_sections(Scenario, {"heuristics": HeuristicConfig, "solver": SolverConfig},
                              cell / "run" / "config.toml")


def load_controller(cell: Path, method: str):
    """(policy, scenario) that a cell of ``method`` trained, solved or configured."""
    from mfg.solution_file import load_solution
    from rl.methods import METHODS, Kind, make_heuristic
    from rl.mfg_policy import solved_controller

    kind = METHODS[method].kind
    if kind is Kind.LEARNER:
        from rl.learned import load_policy

        return load_policy(cell / "run")
    scenario, parts = cell_configs(cell)
    if kind is Kind.HEURISTIC:
        return make_heuristic(method, parts["heuristics"]), scenario
    # v* with its own polling model's rule (a matching solution polls by the assignment)
    return solved_controller(load_solution(cell / "solution"), parts["solver"],
                             parts["heuristics"].matching_weight), scenario


def _records(cell: Path) -> Path:
    folder = cell / RECORDS_DIR
    folder.mkdir(exist_ok=True)
    return folder


def record_trajectory(cell: Path, method: str) -> None:
    """One seeded episode (the run's seed) of the cell's controller, every UAV's path."""
    from mfg.system.layouts import scenario_sensors
    from rl.core import SwarmCore
    from rl.evaluate import episode_rngs, run_episodes

    policy, scenario = load_controller(cell, method)
    core = SwarmCore(scenario, 1)
    track: list[np.ndarray] = []
    env_rng, policy_rng = episode_rngs(scenario.seed)
    # The core updates positions in place: keep copies.
    run_episodes(policy, core, env_rng, policy_rng,
                 lambda c: track.append(c.state.pos[0].copy()))
    np.savez_compressed(_records(cell) / TRAJECTORY, path=np.stack(track),
                        sensors=scenario_sensors(scenario), area=scenario.area)


def record_positions(cell: Path, method: str, episodes: int) -> None:
    """Every UAV's position per slot over ``episodes`` seeded episodes; an mfg cell also
    records its PDE density's sampling floor for as many positions."""
    from compare.evaluation.density import episode_positions

    policy, scenario = load_controller(cell, method)
    positions, _ = episode_positions(policy, scenario, episodes, scenario.seed)
    np.savez_compressed(_records(cell) / POSITIONS, positions=positions)
    if method == "mfg":
        record_floor(cell, scenario, episodes * scenario.num_uavs)


def pde_per_slot(solution, episode_slots: int) -> np.ndarray:
    """The PDE density at the slot boundaries t = k Δt, k = 0..K (the simulator's times)."""
    per_slot = (len(solution.t) - 1) // episode_slots
    return solution.m[::per_slot]


def record_floor(cell: Path, scenario, samples: int) -> None:
    """The W1 per slot that ``samples`` draws from the cell's own PDE density leave."""
    from compare.evaluation.metrics import sampling_floor
    from mfg.solution_file import load_solution

    pde = pde_per_slot(load_solution(cell / "solution"), scenario.episode_slots)
    _, w1 = sampling_floor(pde, samples, scenario.area, np.random.default_rng(scenario.seed))
    np.savez_compressed(_records(cell) / FLOOR, w1=w1)


def record_consistency(cell: Path, episodes: int) -> None:
    """An mfg cell's two consistency checks (:mod:`compare.evaluation.consistency`) as rows: the
    AoI gap
    over ``episodes`` episodes per swarm size, the density error over
    min(AGENTS_PER_SIZE, AGENTS_PER_EPISODE x ``episodes``) UAVs per size."""
    from compare.evaluation.consistency import aoi_gap_vs_swarm_size, density_error_vs_swarm_size
    from mfg.solution_file import load_solution

    scenario, parts = cell_configs(cell)
    solution = load_solution(cell / "solution")
    agents = min(AGENTS_PER_SIZE, AGENTS_PER_EPISODE * episodes)
    density = density_error_vs_swarm_size(solution, scenario, list(SWARM_SIZES),
                                          agents_per_size=agents, nbin=COARSE_BINS,
                                          seed=scenario.seed)
    record: dict[str, Any] = {"sizes": list(SWARM_SIZES),
                              "density_error": [dataclasses.asdict(r) for r in density]}
    if scenario.poll_capacity != 1.0:  # the check scales the capacity from 1 at I_ref
        record |= {"aoi_gap": None, "aoi_gap_skipped": "poll_capacity != 1"}
    else:
        ref = scenario.num_uavs
        sizes = [i for i in (ref, 10 * ref, 100 * ref) if i <= MAX_GAP_UAVS]
        gap = aoi_gap_vs_swarm_size(solution, scenario, sizes, reference_uavs=ref,
                                    episodes=episodes,
                                    temperature=parts["solver"].polling_temperature,
                                    seed=scenario.seed)
        record["aoi_gap"] = [dataclasses.asdict(r) for r in gap]
    write_text(_records(cell) / CONSISTENCY, json.dumps(record, indent=1) + "\n")


def write_record(cell: Path, record: str, method: str, episodes: int) -> None:
    """Write the record named ``record`` (trajectory, positions or consistency) of the cell's
    ``method``; ``episodes``: the positions' seeded episodes, the consistency check's per
    swarm size (the trajectory is one episode)."""
    writers = {"trajectory": lambda: record_trajectory(cell, method),
               "positions": lambda: record_positions(cell, method, episodes),
               "consistency": lambda: record_consistency(cell, episodes)}
    writers[record]()


def read_record(cell: Path, name: str) -> Any:
    """A record of a finished cell: the arrays of an ``.npz``, the data of a ``.json``; None
    when the cell has none (a cell finished before its experiment asked for it)."""
    path = cell / RECORDS_DIR / name
    if not path.is_file():
        return None
    if path.suffix == ".json":
        return json.loads(path.read_text(encoding="utf-8"))
    with np.load(path) as data:
        return {k: data[k] for k in data.files}
