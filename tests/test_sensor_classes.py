"""The class form of the matching model (mfg/sensor_classes.py): a class of coincident sensors
is exactly those sensors one by one; classes of nearby sensors predict the per-sensor AoI;
the class histograms keep their mass; the automatic class grid resolves the radio range; the
solver picks the form itself and records it; solution files without the class arrays load."""

import json

import numpy as np
import pytest

from mfg import matching
from mfg.nash import make_problem, policy_flow, solve_nash
from mfg.runs.config import UserInputError
from mfg.sensor_classes import (
    BLOCK_OF_HALF_LINK,
    GRID_CELL_OF_HALF_LINK,
    MAX_CLASS_N,
    auto_assignment_n,
    auto_class_n,
    auto_grid_n,
    class_links,
    half_link_distance,
    make_classes,
    one_class_per_sensor,
    pick_form,
    sensor_model,
)
from mfg.solver_config import SolverConfig
from mfg.system.channel import make_link_probability
from mfg.system.layouts import scenario_sensors
from mfg.system.scenario import Scenario

SMALL = Scenario(num_uavs=6, num_sensors=18, episode_slots=10, area=800.0, seed=3)


def problem(scenario, sensors=None, **kw):
    cfg = SolverConfig(n=kw.pop("n", 12), polling="matching", jit=False, **kw)
    return make_problem(scenario, cfg, sensors)


def hovering(pr):
    zero = np.zeros((pr.steps, pr.grid.n, pr.grid.n))
    return policy_flow(pr, zero, zero)


def coincident_problems():
    """Six places, three sensors on each: per sensor (18) and as classes (6 of count 3)."""
    places = np.random.default_rng(0).uniform(0.0, 800.0, (6, 2))
    sensors = np.repeat(places, 3, axis=0)
    one = problem(SMALL, sensors, sensor_form="sensors")
    cls = problem(SMALL, sensors, sensor_form="classes", class_n=64)
    assert one.ages.form == "sensors" and cls.ages.form == "classes"
    assert cls.ages.num_classes == 6 and cls.ages.num_sensors == 18
    return one, cls


def test_a_class_of_coincident_sensors_is_those_sensors_one_by_one(monkeypatch):
    """Sensors on one place are equal columns of the program: the class form (one class of
    count 3 per place) has the same program, so the same mean ages per place, gains and
    predicted AoI, to round-off, where every nonempty bin is a column (mass floor 0). The
    program may split a place's polls unevenly over its sensors (it is degenerate), so the
    sensors' own ages differ but their mean is the class's age."""
    monkeypatch.setattr(matching, "MASS_FLOOR", 0.0)
    one, cls = coincident_problems()
    flow = hovering(one)
    a1, g1 = one.ages.ages_and_gains(flow.rho.reshape(one.steps, -1), one.a0, one.dt)
    a2, g2 = cls.ages.ages_and_gains(flow.rho.reshape(cls.steps, -1), cls.a0, cls.dt)
    per_place = one.ages.sensor_ages(a1).reshape(-1, 6, 3).mean(axis=2)
    assert cls.ages.sensor_ages(a2)[:, ::3] == pytest.approx(per_place, rel=1e-12)
    assert cls.ages.aoi_integral(a2) == pytest.approx(one.ages.aoi_integral(a1), rel=1e-13)
    assert g2 == pytest.approx(g1, rel=1e-12, abs=1e-12)


def test_coincident_sensors_equilibrium_with_the_mass_floor():
    """With the solver's mass floor (a bin under 1e-9 of a sensor is no column) a place's
    sensors and its class cross the floor at different slots; the equilibria agree to 1e-6."""
    one, cls = coincident_problems()
    s1, s2 = solve_nash(one), solve_nash(cls)
    assert s1.converged and s2.converged
    assert s2.metrics["social_cost"] == pytest.approx(s1.metrics["social_cost"], rel=1e-6)


def test_class_links_are_the_members_mean_link():
    sc = SMALL
    sensors = scenario_sensors(sc)
    pr = problem(sc)
    d = np.linalg.norm(pr.grid.points[:, None] - sensors[None], axis=2)
    exact = make_link_probability(sc)(d)
    assert class_links(sc, pr.grid, sensors, one_class_per_sensor(len(sensors))).toarray() \
        == pytest.approx(exact, rel=1e-14)
    classes = make_classes(sensors, sc.area, 3)
    mean = np.stack([exact[:, classes.members == c].mean(axis=1)
                     for c in range(classes.num_classes)], axis=1)
    assert class_links(sc, pr.grid, sensors, classes).toarray() == pytest.approx(mean,
                                                                                 rel=1e-12)
    # on a field larger than the radio range the far cells are cut: an error below 1e-12
    wide = Scenario(num_uavs=6, num_sensors=30, area=12000.0, seed=4)
    far = problem(wide, n=24)
    sensors = scenario_sensors(wide)
    d = np.linalg.norm(far.grid.points[:, None] - sensors[None], axis=2)
    classes = make_classes(sensors, wide.area, 6)
    with np.errstate(under="ignore"):  # far links underflow: they are 0
        exact = make_link_probability(wide)(d)
        mean = np.stack([exact[:, classes.members == c].mean(axis=1)
                         for c in range(classes.num_classes)], axis=1)
    cut = class_links(wide, far.grid, sensors, classes)  # sparse: the cells in range only
    assert np.abs(cut.toarray() - mean).max() < 1e-12 and cut.nnz < 0.9 * np.prod(cut.shape)
    assert classes.counts.sum() == len(sensors)


def test_class_form_predicts_the_per_sensor_aoi_within_one_percent():
    """Nearby sensors in one class (100 sensors in the 4 x 4 cells of 200 m, far coarser than
    the automatic 66 m): the equilibrium's predicted AoI within 1% of the per-sensor one
    (benchmarks/massive_solve.py measures J = 300 and 3,000 on the default grids)."""
    sc = Scenario(num_uavs=10, num_sensors=100, episode_slots=10, area=800.0, seed=1)
    one = solve_nash(problem(sc, sensor_form="sensors"))
    pr = problem(sc, sensor_form="classes", class_n=4)
    cls = solve_nash(pr)
    assert pr.ages.num_classes == 16
    assert one.converged and cls.converged
    ratio = cls.metrics["social_cost"] / one.metrics["social_cost"]
    assert abs(ratio - 1.0) < 0.01, ratio


def test_class_histograms_keep_their_mass_and_refresh_at_most_their_sensors():
    sc = Scenario(num_uavs=6, num_sensors=60, episode_slots=10, area=800.0, seed=2)
    pr = problem(sc, sensor_form="classes", class_n=4)
    model = pr.ages
    flow = hovering(pr)
    a, prices = model.run(flow.rho.reshape(pr.steps, -1), pr.a0, pr.dt)
    ages, mass = model.split(a)  # (K+1, M, C)
    R, M = model.age_classes, model.num_classes
    assert np.all(mass >= 0.0) and np.all(prices >= 0.0)
    assert mass.sum(axis=2) == pytest.approx(np.ones((pr.steps + 1, M)))
    for k in range(pr.steps):
        fresh = mass[k + 1][:, R + k]  # the share of each class's sensors refreshed in slot k
        assert np.all(fresh <= 1.0 + 1e-12)
        assert fresh @ model.counts <= sc.num_uavs + 1e-9  # as many as the swarm polls
        moved = np.where(mass[k] > 0.0, mass[k] - mass[k + 1], 0.0)
        moved[:, R + k] = 0.0
        assert np.all(moved >= -1e-12)
    # every sensor has its class's age; the mean over sensors weighs classes by their counts
    per_sensor = model.sensor_ages(a)
    assert per_sensor.shape == (pr.steps + 1, sc.num_sensors)
    assert model.aoi_integral(a) == pytest.approx(sc.slot * per_sensor[1:].mean(axis=1).sum())


def test_auto_grids_resolve_the_radio_range():
    """The PDE cell is 32 per side, or the largest at most 1/4 of the distance where p_link
    halves on a large field; the automatic class grid is the PDE's own."""
    for sc in (Scenario(), Scenario(area=7071.0), Scenario(altitude=60.0, area=2000.0)):
        d = half_link_distance(sc)
        p = make_link_probability(sc)
        assert float(p(np.array([d]))[0]) == pytest.approx(0.5 * float(p(np.zeros(1))[0]),
                                                           rel=1e-9)
        grid_n = auto_grid_n(sc)  # 32, or cells of at most 1/4 of it on a large field
        assert sc.area / grid_n <= GRID_CELL_OF_HALF_LINK * d
        assert grid_n == 32 or sc.area / (grid_n - 1) > GRID_CELL_OF_HALF_LINK * d
        assert auto_class_n(grid_n) == grid_n
    assert auto_grid_n(Scenario()) == 32 and auto_grid_n(Scenario(area=2500.0)) == 32
    assert auto_grid_n(Scenario(area=7071.0)) == 54
    assert auto_class_n(10**6) == MAX_CLASS_N


def test_auto_assignment_blocks_resolve_the_radio_range():
    """8 x 8 blocks, or blocks of at most 3/4 of the half-link distance on a large field (a
    block pools its UAVs into one supply); never finer than the PDE's cells."""
    for area in (1000.0, 3162.0, 7071.0, 31623.0):
        sc = Scenario(area=area)
        blocks = auto_assignment_n(sc, auto_grid_n(sc))
        assert sc.area / blocks <= BLOCK_OF_HALF_LINK * half_link_distance(sc) or blocks == 8
        assert blocks == 8 or sc.area / (blocks - 1) > BLOCK_OF_HALF_LINK * half_link_distance(sc)
    assert auto_assignment_n(Scenario(), 32) == 8  # the paper's field: unchanged
    assert auto_assignment_n(Scenario(area=3162.0), 32) == 8
    assert auto_assignment_n(Scenario(area=7071.0), 54) == 18
    assert auto_assignment_n(Scenario(area=7071.0), 12) == 12  # no finer than the grid
    from mfg.nash import resolve_grid

    cfg = resolve_grid(Scenario(area=7071.0), SolverConfig())
    assert (cfg.n, cfg.assignment_n) == (54, 18)
    assert resolve_grid(Scenario(), SolverConfig(assignment_n=4)).assignment_n == 4


def test_the_solver_picks_the_form_and_a_setting_forces_either():
    assert sensor_model(Scenario(), "auto", 0, 32).form == "sensors"  # 100 sensors, 1024 cells
    assert sensor_model(Scenario(num_sensors=300), "auto", 0, 32).form == "sensors"
    assert sensor_model(Scenario(num_sensors=3000), "auto", 0, 32).form == "classes"
    assert sensor_model(Scenario(num_sensors=300), "auto", 0, 16).form == "classes"
    assert sensor_model(Scenario(num_sensors=300), "sensors", 0, 32).form == "sensors"
    assert sensor_model(Scenario(), "classes", 0, 32).form == "classes"
    spread = Scenario(num_sensors=300, sampling_rate=0.5, sampling_rate_spread=0.3)
    assert sensor_model(spread, "auto", 0, 16).form == "sensors"  # members must be exchangeable
    with pytest.raises(UserInputError, match="sampling_rate_spread"):
        pick_form("classes", 300, 16, np.array([0.1, 0.2]))
    with pytest.raises(UserInputError, match="sensor_form"):
        SolverConfig(sensor_form="density")


TINY = ["--set", "num_uavs=4", "--set", "num_sensors=40", "--set", "episode_slots=6",
        "--set", "solver.n=8", "--set", "solver.class_n=4", "--no-figures"]


def test_solve_mfg_records_the_form_and_its_solution_flies(tmp_path):
    from compare.cli import main as compare_main
    from mfg.cli import main as solve_main
    from mfg.solution_file import load_solution

    out = tmp_path / "cls"
    assert solve_main([*TINY, "--out", str(out)]) == 0
    model = json.loads((out / "summary.json").read_text())["sensor_model"]
    assert model == {"form": "classes", "sensors": 40, "columns": model["columns"],
                     "class_n": 4, "class_cell_m": 250.0, "assignment_n": 8,
                     "assignment_block_m": 125.0}
    sol = load_solution(out)
    assert sol.sensor_class is not None and sol.sensor_class.shape == (40,)
    assert sol.aoi.shape[1] == 40  # per sensor: its class's ages
    assert compare_main(["evaluate-mfg", "--solution", str(out), "--eval-episodes", "2",
                         "--out", str(tmp_path / "eval")]) == 0
    per = tmp_path / "per"
    assert solve_main([*TINY, "--set", "solver.sensor_form=sensors", "--out", str(per)]) == 0
    assert json.loads((per / "summary.json").read_text())["sensor_model"] == {
        "form": "sensors", "sensors": 40, "columns": 40, "assignment_n": 8,
        "assignment_block_m": 125.0}
    assert load_solution(per).sensor_class is None


def test_a_solution_file_without_the_class_arrays_still_loads(tmp_path):
    """A file without the class arrays (the per-sensor form, and files written before the
    class form with their config's digest) loads as the per-sensor form."""
    from mfg.solution_file import SOLUTION_KEYS, load_solution

    n, K, J = 4, 3, 5
    arrays = {"x": np.arange(n) + 0.5, "y": np.arange(n) + 0.5, "t": np.arange(K + 1.0),
              "m": np.full((K + 1, n, n), 1 / 16), "vx": np.zeros((K, n, n)),
              "vy": np.zeros((K, n, n)), "u": np.zeros((K + 1, n, n)),
              "aoi": np.ones((K + 1, J)), "sensors": np.ones((J, 2))}
    assert set(arrays) == set(SOLUTION_KEYS)
    import tomli_w

    from mfg.solution_file import DIGEST_KEY, config_digest

    config = {"area": 4.0}  # the digest of the config it was solved with, beside it
    (tmp_path / "config.toml").write_text(tomli_w.dumps(config))
    np.savez_compressed(tmp_path / "solution.npz", **arrays,
                        **{DIGEST_KEY: np.array(config_digest(config))})
    sol = load_solution(tmp_path)
    assert sol.sensor_class is None and sol.aoi.shape == (K + 1, J)


def test_a_region_fits_its_size_checks_on_the_links_in_range():
    """At 31.6 km (239 x 239 cells, as many classes) the dense links would need ~98 GiB; the
    class form stores a cell's links to the classes in range only, which the size checks
    count: the region is not refused, and its estimate is a few GB."""
    from mfg.nash import check_problem_size, resolve_grid
    from mfg.sensor_classes import classes_in_range
    from mfg.solve_run import solve_estimate

    region = Scenario(num_uavs=20000, num_sensors=100000, area=31623.0)
    cfg = resolve_grid(region, SolverConfig())
    assert cfg.n == 239
    model = sensor_model(region, "auto", 0, cfg.n)
    assert model.form == "classes" and model.class_n == 239
    in_range = classes_in_range(region, 239)
    assert 1000 < in_range < 2000 and model.columns(100000) == in_range  # not 239^2
    check_problem_size(region, cfg)  # no refusal
    need, _ = solve_estimate(region, cfg)
    assert need < 8 * 2**30
    # the per-sensor form of the same region is still refused
    with pytest.raises(UserInputError, match="cells x sensors"):
        check_problem_size(region, SolverConfig(n=239, sensor_form="sensors"))
