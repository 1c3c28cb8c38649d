"""The polling models of the mean-field game (``solver.polling``; docs/model.md §4 and §4b), one
registry entry each.

A polling model is how the UAV mass polls the sensors in the PDE: the proportional rule (a UAV
at x polls sensor j with probability ~ (a_j p_link)^(1/tau), the paper's continuum rule) or the
matching program (each slot a transport program assigns the UAV mass to the sensors, one poll
per sensor; mfg/matching.py). Everything the code needs to know about a model is in its
:class:`PollingModel` entry: its age model (what the solver couples to), the simulator's
polling rules that fly its solution (:class:`rl.mfg_policy.MFGPolicy`), whether it has a
cooperative optimum, and the default deviations of its ε-Nash certificate. Modules ask the
entry (:func:`polling_model`), never the name; adding a model is one :func:`register` call
(:func:`registered` does it for the length of a ``with`` block, as the tests do).
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np

from mfg.runs.config import UserInputError

if TYPE_CHECKING:
    from mfg.grid import Grid
    from mfg.system.scenario import Scenario


class AgeSettings(Protocol):
    """The solver's settings as a polling model reads them (the ``[solver]`` table,
    :class:`mfg.solver_config.SolverConfig`, which is not imported here: it names this
    registry as the choices of ``solver.polling``), read-only. A model that reads another key
    adds it here."""

    @property
    def polling_temperature(self) -> float: ...

    @property
    def sensor_form(self) -> str: ...

    @property
    def class_n(self) -> int: ...

    @property
    def matching_classes(self) -> int: ...

    @property
    def matching_temperature(self) -> float: ...

    @property
    def assignment_n(self) -> int: ...


# (scenario, solver settings, grid, sensor coordinates (J, 2), PDE steps per slot) -> (the age
# model, its initial ages): an object with the interface of mfg.aging.AgeModel
AgeModelMaker = Callable[["Scenario", AgeSettings, "Grid", np.ndarray, int],
                         tuple[Any, np.ndarray]]
# (scenario, solver settings, grid cells per side) -> the columns of the age model's per-cell
# arrays (the sensors, or their age classes): what the size checks count before building it
ColumnCount = Callable[["Scenario", AgeSettings, int], int]


@dataclass(frozen=True)
class PollingModel:
    """One polling model: what the solver, the simulator and the certificate ask of it."""

    name: str  # the value of solver.polling
    make_ages: AgeModelMaker
    columns: ColumnCount
    # the simulator's polling rules that fly a solution of this model (names of
    # rl.mfg_policy.POLLING_RULES), the controller's own first; the others are refused
    rules: tuple[str, ...]
    controller: str  # how its controller polls, in words (the certificate's page)
    # whether mfg.cooperative can solve its social optimum (it differentiates the age model)
    cooperative: bool
    # the hand-designed deviations of its certificate (certify.deviations = auto)
    deviations: str
    # floats of its age state per PDE step (the memory estimate: the solve keeps it for every
    # step); None: one per column
    state_floats: ColumnCount | None = None
    # whether its slot program pools the UAV mass by assignment blocks (solver.assignment_n),
    # whose count the solve's time estimate must weigh (mfg.solve_run.solve_estimate)
    blocks: bool = False


POLLING_MODELS: dict[str, PollingModel] = {}  # by name, in registration order


def register(model: PollingModel) -> PollingModel:
    """Add ``model`` to the registry (a name already there is refused)."""
    if model.name in POLLING_MODELS:
        raise ValueError(f"polling model {model.name!r} is already registered")
    if not model.rules:
        raise ValueError(f"polling model {model.name!r} names no simulator polling rule")
    POLLING_MODELS[model.name] = model
    return model


@contextmanager
def registered(model: PollingModel) -> Iterator[PollingModel]:
    """``model`` in the registry for the length of the ``with`` block."""
    register(model)
    try:
        yield model
    finally:
        del POLLING_MODELS[model.name]


def polling_model(name: str) -> PollingModel:
    """The entry of polling model ``name`` (one line naming the registered ones otherwise)."""
    try:
        return POLLING_MODELS[name]
    except KeyError:
        raise UserInputError(f"solver.polling = {name!r} is not allowed: expected one of"
                             f" {', '.join(POLLING_MODELS)}") from None


def cooperative_models() -> tuple[str, ...]:
    """The names of the models with a cooperative solver (for the refusals that name them)."""
    return tuple(m.name for m in POLLING_MODELS.values() if m.cooperative)


# ----- the two models ---------------------------------------------------------------------
# (mfg.aging / mfg.matching are imported where a model is built: the solver's settings import
# this registry, and reading settings should not load numba)
def proportional_ages(scenario: Scenario, cfg: AgeSettings, grid: Grid, sensors: np.ndarray,
                      substeps: int) -> tuple[Any, np.ndarray]:
    """The proportional rule, every sensor at its expected initial age (the simulator draws
    A_j(0) ~ U[0, initial_aoi_max], docs/model.md §3)."""
    from mfg.aging import make_age_model

    a0 = np.full(sensors.shape[0], max(0.5 * scenario.initial_aoi_max, 1e-9))
    return make_age_model(scenario, grid, sensors, cfg.polling_temperature, substeps), a0


def matching_ages(scenario: Scenario, cfg: AgeSettings, grid: Grid, sensors: np.ndarray,
                  substeps: int) -> tuple[Any, np.ndarray]:
    """The matching program, each sensor's initial ages in classes."""
    from mfg.matching import make_matching_model
    from mfg.sensor_classes import sensor_model

    model = sensor_model(scenario, cfg.sensor_form, cfg.class_n, grid.n)
    ages = make_matching_model(scenario, grid, sensors, age_classes=cfg.matching_classes,
                               temperature=cfg.matching_temperature,
                               assignment_n=cfg.assignment_n, steps_per_slot=substeps,
                               form=model.form, class_n=model.class_n)
    return ages, ages.initial_ages(scenario.initial_aoi_max)


def sensor_columns(scenario: Scenario, cfg: AgeSettings, n: int) -> int:
    """One column per sensor."""
    return scenario.num_sensors


def class_columns(scenario: Scenario, cfg: AgeSettings, n: int) -> int:
    """One column per sensor class (mfg/sensor_classes.py)."""
    from mfg.sensor_classes import sensor_model

    return sensor_model(scenario, cfg.sensor_form, cfg.class_n, n).columns(scenario.num_sensors)


def matching_state_floats(scenario: Scenario, cfg: AgeSettings, n: int) -> int:
    """The matching model's state per PDE step: an age and a mass for each bin (the initial
    age classes and one per slot) of each sensor, or of each class (at most one per cell of
    the class grid): 1.7 GB per copy of the states at the 31.6 km region."""
    from mfg.sensor_classes import sensor_model

    model = sensor_model(scenario, cfg.sensor_form, cfg.class_n, n)
    columns = (scenario.num_sensors if model.form == "sensors"
               else min(scenario.num_sensors, model.class_n**2))
    return 2 * columns * (cfg.matching_classes + scenario.episode_slots)


PROPORTIONAL = register(PollingModel(
    "proportional", proportional_ages, sensor_columns, rules=("sample", "max", "expected"),
    controller="the sampling polling rule", cooperative=True,
    deviations="hover,myopic,mfg-max,mfg-aware,greedy"))
# the matching program's solution is piecewise linear in the density, with no derivative
# where the assignment changes: it is solved as a Nash game only
MATCHING = register(PollingModel(
    "matching", matching_ages, class_columns, rules=("matching",),
    controller="the finite swarm's assignment on the realised ages", cooperative=False,
    deviations="hover,myopic,mfg-max,mfg-reply,greedy", state_floats=matching_state_floats,
    blocks=True))
DEFAULT_POLLING = MATCHING.name  # solver.polling's default (docs/model.md §4b)
# the model of a record that names none: certify cells were written without "polling" while
# the proportional model was the only one
UNRECORDED_POLLING = PROPORTIONAL.name
