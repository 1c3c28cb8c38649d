"""The solution file of ``solve-mfg``: what it holds, how it is written, read and checked
against a scenario. Every reader (the simulator's MFG controller in :mod:`rl.mfg_policy`, the
learner's guide in :mod:`rl.guide`, ``mfaoi-compare``) goes through this module.

A ``solve-mfg`` results folder DIR holds

- ``DIR/solution.npz`` (the first mode solved; ``solution_cooperative.npz`` beside it for
  ``--mode both``), the arrays of :class:`SavedSolution`, float64, with n cells per side,
  K PDE steps (``episode_slots`` x the substeps per slot) and J sensors:

      x, y     (n,)          cell centres, m (the same for both axes: the area is [0, L]^2)
      t        (K+1,)        times of the PDE steps, s (t[-1] = the horizon)
      m        (K+1, n, n)   the population density, sum m h^2 = 1
      vx, vy   (K, n, n)     the feedback velocity during step k, m/s
      u        (K+1, n, n)   the value (a UAV's cost-to-go, s of AoI summed over sensors)
      aoi      (K+1, J)      the sensors' expected ages a_j(t), s
      sensors  (J, 2)        the sensor coordinates, m
      sensor_class (J,)      optional, solved in the class form (mfg/sensor_classes.py):
                             every sensor's class (its ages are its class's); absent in the
                             per-sensor form and in files written before the class form

- ``DIR/config.toml``: the scenario it was solved for (top level) and the solver settings
  (``[solver]``). The model is read from there, not from the arrays: ``solver.polling`` (the
  proportional rule or the matching program, whose entry names the simulator's polling rules
  that fly the solution, :attr:`mfg.polling_models.PollingModel.rules`) and
  ``solver.polling_temperature`` (which the npz does not record).

- ``config_sha256`` in the npz: the digest of the settings it was solved with (the
  ``config.toml`` written beside it, as values: :func:`config_digest`), so that the arrays
  and the config they claim stay together.

A reader refuses, in one line naming the file and what is wrong: a missing, truncated or
foreign file (a FIFO or device named as such), a missing array, non-real, NaN or infinite
values, inconsistent shapes, arrays outside their physical range (a negative density, a
mass other than 1, negative ages, times not increasing from 0, cells not evenly spaced,
sensors outside the area), a ``config.toml`` edited after the solve (or a file that records
no digest), and a solution of another scenario (area, sensors, horizon; or any setting of
``config.toml``).
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
from collections.abc import Collection, Mapping
from dataclasses import dataclass
from pathlib import Path
from types import MappingProxyType
from typing import Any, Protocol

import numpy as np

from mfg.runs.config import (
    UserInputError,
    check_regular_file,
    first_difference,
    flatten,
    load_with_sections,
    read_toml,
    to_mapping,
)
from mfg.solver_config import SolverConfig
from mfg.system.scenario import Scenario

SOLUTION_FILE = "solution.npz"
COOPERATIVE_SOLUTION_FILE = "solution_cooperative.npz"  # beside it under --mode both
CONFIG_FILE = "config.toml"
SOLUTION_KEYS = ("x", "y", "t", "m", "vx", "vy", "u", "aoi", "sensors")
DIGEST_KEY = "config_sha256"  # in the npz: the digest of the config it was solved with
MASS_RTOL = 1e-6  # |sum m h^2 - 1|: the solver conserves mass to round-off (~1e-14)
DENSITY_ATOL = 1e-6  # m >= -DENSITY_ATOL / L^2: rounding below zero, not a negative density
OPTIONAL_KEYS = ("sensor_class",)  # written where not None; older files lack them


@dataclass(frozen=True)
class SavedSolution:
    """The arrays of a solution file (the table of the module docstring). ``u`` is None when
    read without the value (:func:`load_solution`; :func:`read_value` reads it)."""

    x: np.ndarray  # (n,) cell centres, m
    y: np.ndarray  # (n,)
    t: np.ndarray  # (K+1,) s
    m: np.ndarray  # (K+1, n, n) density, Σ m h² = 1
    vx: np.ndarray  # (K, n, n) feedback velocity during step k, m/s
    vy: np.ndarray
    aoi: np.ndarray  # (K+1, J) expected ages a_j(t), s
    sensors: np.ndarray  # (J, 2)
    u: np.ndarray | None = None  # (K+1, n, n) value, s of AoI
    sensor_class: np.ndarray | None = None  # (J,) the class form's classes; None: per sensor

    @property
    def length(self) -> float:
        """The side L of the square area, from the symmetric cell centres."""
        return float(self.x[0] + self.x[-1])  # cell centres are symmetric in [0, L]


def config_digest(config: Mapping[str, Any]) -> str:
    """SHA-256 of a config's values (key order, comments and layout of its TOML aside)."""
    text = json.dumps(config, sort_keys=True, separators=(",", ":"), default=list)
    return hashlib.sha256(text.encode("utf-8")).hexdigest()


def save_solution(path: str | Path, solution: SavedSolution, config: Mapping[str, Any]
                  ) -> None:
    """Write every array of the contract (``u`` included) to ``path``, compressed, with the
    digest of ``config``, the settings it was solved with (written beside it as
    ``config.toml``)."""
    if solution.u is None:
        raise ValueError("a solution file holds the value u: got u = None")
    keys = [*SOLUTION_KEYS, *(k for k in OPTIONAL_KEYS if getattr(solution, k) is not None)]
    np.savez_compressed(path, **{k: getattr(solution, k) for k in keys},
                        **{DIGEST_KEY: np.array(config_digest(config))})


def solution_path(path: str | Path) -> Path:
    """The solution file of ``path``: the folder's ``solution.npz``, or the file itself."""
    p = Path(path)
    return p / SOLUTION_FILE if p.is_dir() else p


def has_solution(folder: str | Path) -> bool:
    """Whether ``folder`` holds a solution file (a finished ``solve-mfg`` run)."""
    return (Path(folder) / SOLUTION_FILE).is_file()


def real_array(a: np.ndarray, key: str, where: str) -> np.ndarray:
    """``a`` as floats, refusing what a float cannot hold without loss (a complex array
    would lose its imaginary part, an object or text array is not numbers)."""
    if a.dtype.kind not in "biuf":
        raise UserInputError(f"{where}: array {key} has dtype {a.dtype}: expected real numbers")
    return np.asarray(a, dtype=float)


def load_solution(path: str | Path) -> SavedSolution:
    """Read and check a solution file (a folder or its ``solution.npz``), all but the value
    u: a missing, truncated or foreign file, a missing array, NaN or infinite values and
    inconsistent shapes are one-line errors."""
    p = solution_path(path)
    if not (p.exists() or p.is_symlink()):
        raise UserInputError(f"solution file {str(p)!r} does not exist (run solve-mfg first)")
    check_regular_file(p, "solution file")  # a FIFO or device is named as what it is
    where = f"solution file {str(p)!r}"
    try:
        with p.open("rb") as fh:  # our handle: np.load leaks its own when the zip is broken
            if fh.read(4) != b"PK\x03\x04":  # every .npz is a zip archive
                raise UserInputError(f"{where} is not a solve-mfg .npz archive (wrong file"
                                     " type)")
            fh.seek(0)
            data = np.load(fh, allow_pickle=False)
            missing = [k for k in SOLUTION_KEYS if k not in data.files]
            if missing:
                raise UserInputError(f"{where} lacks {', '.join(missing)}")
            arrays = {k: real_array(data[k], k, where) for k in SOLUTION_KEYS if k != "u"}
            arrays.update({k: real_array(data[k], k, where) for k in OPTIONAL_KEYS
                           if k in data.files})
            recorded = data[DIGEST_KEY] if DIGEST_KEY in data.files else None
            data.close()
    except UserInputError:
        raise
    except Exception as exc:  # zipfile.BadZipFile, zlib.error, EOFError, ValueError, ...
        raise UserInputError(f"{where} cannot be read (truncated or corrupt):"
                             f" {type(exc).__name__}: {exc}") from None
    for k, a in arrays.items():
        if not np.isfinite(a).all():
            raise UserInputError(f"{where}: array {k} holds NaN or infinite values")
    sol = SavedSolution(**arrays)
    n, steps = len(sol.x), len(sol.t) - 1
    if sol.x.ndim != 1 or n < 2 or sol.t.ndim != 1 or steps < 1 or \
            sol.m.shape != (steps + 1, n, n) or sol.vx.shape != (steps, n, n) or \
            sol.vy.shape != sol.vx.shape or sol.sensors.ndim != 2 or \
            sol.sensors.shape[1] != 2 or sol.aoi.shape != (steps + 1, len(sol.sensors)) or \
            (sol.sensor_class is not None and sol.sensor_class.shape != (len(sol.sensors),)):
        raise UserInputError(f"{where} has inconsistent array shapes")
    check_physical(sol, where)
    check_digest(p, recorded, where)
    return sol


def check_physical(sol: SavedSolution, where: str) -> None:
    """The arrays in their physical range, or one line naming the first that is not."""
    n, length = len(sol.x), sol.length
    h = length / n
    if not (length > 0 and np.allclose(sol.x, (np.arange(n) + 0.5) * h, rtol=1e-9, atol=0)
            and np.array_equal(sol.x, sol.y)):
        raise UserInputError(f"{where}: the cell centres x, y are not n = {n} evenly spaced"
                             " centres of [0, L]")
    if sol.t[0] != 0 or not np.all(np.diff(sol.t) > 0):
        raise UserInputError(f"{where}: the times t do not increase from 0")
    if sol.m.min() < -DENSITY_ATOL / length**2:
        raise UserInputError(f"{where}: the density m is negative ({sol.m.min():.3g} per m²)")
    mass = sol.m.sum(axis=(1, 2)) * h * h
    worst = int(np.argmax(np.abs(mass - 1)))
    if abs(mass[worst] - 1) > MASS_RTOL:
        raise UserInputError(f"{where}: the density's mass is {mass[worst]:.9g} at step"
                             f" {worst}, not 1 (tolerance {MASS_RTOL:g})")
    if sol.aoi.size and sol.aoi.min() < 0:
        raise UserInputError(f"{where}: the expected ages aoi are negative"
                             f" ({sol.aoi.min():.3g} s)")
    if sol.sensors.size and (sol.sensors.min() < 0 or sol.sensors.max() > length):
        raise UserInputError(f"{where}: sensors lie outside the area [0, {length:g}] m")


def check_digest(npz: Path, recorded: np.ndarray | None, where: str) -> None:
    """The ``config.toml`` beside ``npz`` must be the one it was solved with (the digest the
    npz records); a solution that records none is refused too (no way to tell)."""
    cfg = npz.parent / CONFIG_FILE
    if recorded is None or recorded.dtype.kind != "U" or recorded.shape != ():
        raise UserInputError(f"{where} records no digest of the config it was solved with"
                             " (written by an older solve-mfg or by hand): solve again")
    if not (cfg.exists() or cfg.is_symlink()):
        raise UserInputError(f"{where} has no {CONFIG_FILE} beside it (name a solve-mfg"
                             " results folder)")
    if config_digest(read_toml(cfg)) != str(recorded):
        raise UserInputError(f"{str(cfg)!r} is not the config {str(npz)!r} was solved with"
                             " (it was edited after the solve): restore it or solve again")


def read_value(folder: str | Path, sol: SavedSolution, where: str) -> np.ndarray:
    """The value u of the folder's solution file, which :func:`load_solution` read as ``sol``:
    real, finite, of the density's shape; ``where`` names the file in the errors."""
    try:
        with np.load(solution_path(folder), allow_pickle=False) as data:
            value = real_array(data["u"], "u", where)
    except ValueError as exc:  # an object array (pickle refused); UserInputError passes on
        if isinstance(exc, UserInputError):
            raise
        raise UserInputError(f"{where}: its value u cannot be read: {exc}") from None
    if value.shape != sol.m.shape or not np.isfinite(value).all():
        raise UserInputError(f"{where}: its value u has shape {value.shape}, expected"
                             f" {sol.m.shape} of finite numbers")
    return value


class Simulated(Protocol):
    """What :func:`check_matches` compares a solution with (:class:`rl.core.SwarmCore`)."""

    scenario: Scenario
    sensors: np.ndarray  # (J, 2)


def check_matches(sol: SavedSolution, core: Simulated, label: str = "solution") -> None:
    """The solution must describe the simulator's scenario: same area, sensors and horizon."""
    sc = core.scenario
    if not np.isclose(sol.length, sc.area):
        raise UserInputError(f"area differs: {label} has L = {sol.length:g} m, the scenario"
                             f" has area = {sc.area:g} m")
    if sol.sensors.shape != core.sensors.shape:
        raise UserInputError(f"sensors differ: {label} has {len(sol.sensors)} sensors, the"
                             f" scenario {len(core.sensors)} (same layout, seed and count?)")
    moved = np.flatnonzero(~np.isclose(sol.sensors, core.sensors).all(axis=1))
    if moved.size:
        j = int(moved[0])
        (x, y), (sx, sy) = sol.sensors[j], core.sensors[j]
        raise UserInputError(f"sensors differ: {moved.size} of the {len(sol.sensors)} sensors"
                             f" lie elsewhere; sensor {j} is at ({x:.1f}, {y:.1f}) m in"
                             f" {label}, at ({sx:.1f}, {sy:.1f}) m in the scenario (same"
                             " layout and seed?)")
    steps = len(sol.t) - 1
    if not np.isclose(sol.t[-1], sc.horizon) or steps % sc.episode_slots:
        raise UserInputError(f"horizon differs: {label} covers {sol.t[-1]:g} s in {steps} steps,"
                             f" the scenario {sc.episode_slots} slots of {sc.slot:g} s")


def solved_config(folder: str | Path, missing: str,
                  sections: Mapping[str, type] = MappingProxyType({}),
                  overrides: tuple[str, ...] | list[str] = (),
                  settings: Mapping[str, Any] | None = None
                  ) -> tuple[Scenario, dict[str, Any]]:
    """(scenario, {"solver": SolverConfig, ...}) of the folder's ``config.toml`` with typed
    ``settings`` (by dotted key) and ``overrides`` (``--set`` pairs) over it, and further
    ``sections`` a reader knows; ``missing``: the error when the file is not there."""
    cfg = Path(folder) / CONFIG_FILE
    if not cfg.is_file():
        raise UserInputError(missing)
    return load_with_sections(Scenario, {"solver": SolverConfig, **sections}, cfg, overrides,
                              settings=settings)


def check_solved_for(folder: str | Path, scenario: Scenario, label: str) -> None:
    """The folder's ``config.toml`` must hold this scenario (all but the seed, whose sensor
    layout :func:`check_matches` compares): one line naming the first field that differs;
    ``label`` names the folder (e.g. ``ppo.guide_solution 'DIR'``)."""
    solved, _ = solved_config(folder, f"{label} has no config.toml (name a solve-mfg results"
                                      " folder)")
    differs = first_difference(scenario, solved)
    if differs:
        key, value, theirs = differs
        raise UserInputError(f"{label} was solved for {key} = {theirs!r}, the scenario has"
                             f" {value!r}: solve-mfg --set {key}={value} first")


@dataclass(frozen=True)
class SolutionOptions:
    """The options that name a solution and adapt its scenario (``--solution``, ``--set``,
    ``--seed`` of the commands that fly one; their CLI modules build it), and typed
    ``settings`` by dotted key under ``--set`` (an experiment cell's restated settings)."""

    solution: str | Path
    overrides: tuple[str, ...] = ()
    seed: int | None = None
    settings: tuple[tuple[str, Any], ...] = ()


def load_solution_scenario(options: SolutionOptions,
                           sections: Mapping[str, type] = MappingProxyType({}),
                           unused: Mapping[str, str] = MappingProxyType({}),
                           used: Collection[str] = ()):
    """The solution of ``options.solution``, and its scenario with ``options.overrides``
    (``--set``) and ``options.seed``: (SavedSolution, Scenario, {"solver": ..., **sections}).

    ``--set`` may restate the solution's own settings but not change the model it was solved
    for: a scenario or ``solver.*`` value that differs from the solution's ``config.toml`` is
    refused, naming the field and both values (the PDE's prediction would not be this
    scenario's). ``seed`` is the run's seed (as ``--seed``). ``sections``: further tables the
    command reads (``[heuristics]``), free to set; but a ``--set`` key in a table of
    ``unused`` is refused with its reason (``no heuristic runs in ...``) unless the key is
    one of ``used`` (``heuristics.matching_weight``, which the MFG controller reads)."""
    sol_dir = Path(options.solution)
    sol = load_solution(sol_dir)
    cfg = sol_dir / CONFIG_FILE
    missing = f"solution folder {str(sol_dir)!r} has no config.toml"
    base, base_parts = solved_config(sol_dir, missing, sections)
    scenario, parts = solved_config(sol_dir, missing, sections, options.overrides,
                                    dict(options.settings))
    solved = flatten({**to_mapping(base), **{k: to_mapping(v) for k, v in base_parts.items()}})
    asked = flatten({**to_mapping(scenario), **{k: to_mapping(v) for k, v in parts.items()}})
    for key, value in asked.items():
        if value == solved[key] or key == "seed":
            continue
        table = key.split(".", 1)[0]
        if table in sections:
            if table in unused and key not in used:
                raise UserInputError(f"--set {key} = {value!r} is not used: {unused[table]}")
            continue
        raise UserInputError(f"--set {key} = {value!r} changes the model the solution was"
                             f" solved for ({key} = {solved[key]!r} in {str(cfg)!r}): solve"
                             f" again with solve-mfg --set {key}=..., then use that solution")
    if options.seed is not None:
        scenario = dataclasses.replace(scenario, seed=options.seed)
    return sol, scenario, parts
