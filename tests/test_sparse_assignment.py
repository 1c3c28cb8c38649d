"""The simulator at any J: neighbour lists, the auction, and the sparse matching against the
dense one (rl/neighbours.py, rl/auction.py, rl/sparse_assignment.py)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize import linear_sum_assignment

from mfg.system.scenario import Scenario
from rl.auction import auction
from rl.core import SwarmCore
from rl.evaluate import evaluate
from rl.heuristics import Matching, matching_schedule
from rl.neighbours import NeighbourLists, link_radius
from rl.sparse_assignment import SparseMatcher, sparse_matching_schedule


def _core(i: int, j: int, area: float, seed: int = 0, batch: int = 2) -> SwarmCore:
    core = SwarmCore(Scenario(num_uavs=i, num_sensors=j, area=area, seed=seed), batch)
    core.reset(np.random.default_rng(seed))
    return core


def _total(weight: np.ndarray, sensor: np.ndarray) -> float:
    got = sensor >= 0
    return float(weight[np.flatnonzero(got), sensor[got]].sum())


@pytest.mark.parametrize("tol", [1e-3, 0.01, 0.2])
def test_link_radius_separates_the_links_at_the_tolerance(tol):
    """p_link >= tol exactly within R: on a fine grid of distances and at R itself."""
    p_link = SwarmCore(Scenario(), 1).p_link
    r = link_radius(p_link, tol)
    assert p_link(np.array(r)) >= tol > p_link(np.array(r * (1 + 1e-8)))
    d = np.linspace(0.0, 3.0 * r, 30001)
    assert np.array_equal(p_link(d) >= tol, d <= r)
    assert link_radius(p_link, 0.0) == np.inf


def test_neighbour_lists_hold_exactly_the_pairs_within_the_radius():
    """Every slot, the valid pairs are the (UAV, sensor) pairs within R, also after the UAVs
    moved (the Verlet lists rebuild when one moved more than the skin)."""
    core = _core(30, 400, 3000.0)
    lists = NeighbourLists(core.sensors, 500.0, skin=40.0)
    rng = np.random.default_rng(1)
    for step in range(6):
        near = lists.update(core.state.pos)
        dense = core.distances() <= 500.0
        got = np.zeros_like(dense)
        b, i, _ = np.nonzero(near.valid)
        got[b, i, near.index[near.valid]] = True
        assert np.array_equal(got, dense), step
        core.state.pos[:] = np.clip(core.state.pos + rng.normal(0.0, 15.0, core.state.pos.shape),
                                    0.0, 3000.0)
    assert 1 < lists.rebuilds < 6  # kept while within the skin, rebuilt after


def test_auction_finds_the_optimum_of_random_assignments():
    """Against scipy's Hungarian on random weights (some pairs missing): the same total within
    the stated gap, and the certified gap within it too."""
    rng = np.random.default_rng(2)
    for _ in range(100):
        n = int(rng.integers(1, 30))
        j = int(rng.integers(n, 90))
        w = rng.random((n, j)) * rng.random(j) * 40.0
        w[rng.random((n, j)) < 0.4] = 0.0  # no link
        rows, cols = linear_sum_assignment(w, maximize=True)
        sensor, certified, _ = auction(np.broadcast_to(np.arange(j), (n, j)), w, j, gap=1e-6)
        assert len(set(sensor[sensor >= 0])) == (sensor >= 0).sum()  # distinct sensors
        assert _total(w, sensor) >= w[rows, cols].sum() - 1e-6 * w.max()
        assert certified <= 1e-6 + 1e-12


def _dense_field(n: int, j: int, seed: int = 0) -> np.ndarray:
    """Max-Weight scores p A^2 where every UAV reaches every sensor and ages tie (integers):
    the kind of slot on which the auction fights a price war."""
    rng = np.random.default_rng(seed)
    uav, sensor = rng.random((n, 2)), rng.random((j, 2))
    dist = np.linalg.norm(uav[:, None] - sensor[None], axis=2)
    return 1.0 / (1.0 + np.exp(8.0 * (dist - 0.6))) * rng.integers(1, 21, j) ** 2.0


def test_a_price_war_is_solved_exactly_and_the_budget_changes_no_total(monkeypatch):
    """On a dense field the auction runs out of its bids and the slot is solved exactly (the
    optimum of scipy's Hungarian); without the budget the auction reaches the same total
    within its gap."""
    import rl.auction as auction_module

    n, j = 100, 300
    w = _dense_field(n, j)
    rows, cols = linear_sum_assignment(w, maximize=True)
    cand = np.broadcast_to(np.arange(j), (n, j))
    sensor, certified, bids = auction(cand, w, j)
    assert bids == auction_module.BIDS_PER_UAV * n and certified == 0.0
    assert len(set(sensor[sensor >= 0])) == (sensor >= 0).sum() == n
    assert _total(w, sensor) == pytest.approx(w[rows, cols].sum(), rel=1e-12)
    monkeypatch.setattr(auction_module, "BIDS_PER_UAV", 10**9)
    sensor, certified, bids = auction(cand, w, j)
    assert bids > 200 * n and certified <= 1e-6
    assert _total(w, sensor) >= w[rows, cols].sum() - 1e-6 * w.max()


@pytest.mark.parametrize("n,j", [(7, 30), (30, 12)])  # fewer UAVs than sensors, and more
def test_the_exact_assignment_is_the_hungarian_optimum_with_missing_links(n, j):
    """The fallback alone, where some pairs are no links and some UAVs may stay unassigned."""
    from rl.auction import exact_assignment

    rng = np.random.default_rng(5)
    for _ in range(30):
        w = rng.random((n, j)) * 40.0
        w[rng.random((n, j)) < 0.6] = 0.0
        rows, cols = linear_sum_assignment(w, maximize=True)
        sensor = exact_assignment(np.broadcast_to(np.arange(j), (n, j)), w, j)
        assert len(set(sensor[sensor >= 0])) == (sensor >= 0).sum()
        assert np.all(w[np.arange(n)[sensor >= 0], sensor[sensor >= 0]] > 0)  # links only
        assert _total(w, sensor) == pytest.approx(w[rows, cols].sum(), rel=1e-12)


@pytest.mark.parametrize("i,j", [(12, 60), (25, 20)])  # I <= J, and I > J (further rounds)
def test_sparse_matching_with_every_link_chooses_as_the_dense_one(i, j):
    """Tolerance 0 admits every link: the same sensors as the Hungarian path, slot by slot."""
    core = _core(i, j, 1500.0, seed=3)
    matcher = SparseMatcher(core, 0.0)
    for _ in range(5):
        link = core.p_link(core.distances())
        dense = matching_schedule(link * core.residual_age()[:, None, :], link)
        assert np.array_equal(matcher.schedule(core), dense)
        core.step(np.zeros(dense.shape), np.zeros(dense.shape), dense)


@pytest.mark.parametrize("tol", [0.01, 0.3])
def test_sparse_matching_loses_at_most_the_tolerance(tol):
    """With links dropped below tol: the total expected age removed is within I tol max_j A_j of
    the dense optimum (each UAV forgoes less than tol success), and the sensors are distinct."""
    core = _core(40, 300, 4000.0, seed=4)
    matcher = SparseMatcher(core, tol)
    for _ in range(5):
        resid, link = core.residual_age(), core.p_link(core.distances())
        dense = matching_schedule(link * resid[:, None, :], link)
        sparse = matcher.schedule(core)
        for e in range(core.batch_size):
            w = link[e] * resid[e]
            lost = _total(w, dense[e]) - _total(w, sparse[e])
            assert lost <= core.num_uavs * (tol + 1e-6) * resid[e].max()
            assert len(set(sparse[e])) == core.num_uavs
        core.step(np.zeros(dense.shape), np.zeros(dense.shape), sparse)


def test_sparse_matching_rounds_share_a_sensor_only_when_the_first_is_taken():
    """A UAV whose only candidate another UAV holds is matched in a further round on what the
    first poll leaves, w (1 - p); one with no candidate is marked -1."""
    cand = np.array([[[0, -1], [0, -1], [-1, -1]]])
    link = np.array([[[0.9, 0.0], [0.5, 0.0], [0.0, 0.0]]])
    sensor = sparse_matching_schedule(cand, link, np.array([[10.0, 1.0]]))
    assert sensor.tolist() == [[0, 0, -1]]


def test_matching_policy_sparse_and_dense_score_alike():
    """The heuristic through evaluate(): the sparse path (tolerance 0.01) scores the same
    episodes as the dense one within 0.5%, and identically with tolerance 0."""
    sc = Scenario(num_uavs=20, num_sensors=200, area=2500.0)
    dense = evaluate(Matching(), sc, 2, 0)
    exact = evaluate(Matching(link_tolerance=0.0, sparse_pairs=0), sc, 2, 0)
    near = evaluate(Matching(link_tolerance=0.01, sparse_pairs=0), sc, 2, 0)
    assert np.array_equal(exact.avg_aoi, dense.avg_aoi)
    assert abs(near.mean / dense.mean - 1.0) < 0.005


def test_what_the_lists_leave_out_succeeds_with_less_than_the_tolerance():
    """The tolerance's bound: every pair outside a UAV's list has p_link < tol, every pair in it
    p_link >= tol, so a UAV never polling outside its list forgoes < tol success per slot."""
    core = _core(25, 500, 5000.0)
    matcher = SparseMatcher(core, 0.05)
    near = matcher.lists.update(core.state.pos)  # the sensors by their spatial rank
    p = core.p_link(core.distances())
    inside = np.zeros(p.shape, dtype=bool)
    b, i, _ = np.nonzero(near.valid)
    inside[b, i, matcher.order[near.index[near.valid]]] = True
    assert p[~inside].max() < 0.05 <= p[inside].min()


def test_the_memory_check_counts_the_lists_not_every_pair():
    """The region (I = 20,000, J = 100,000 on 31.6 km): the matching's estimate fits in 8 GB,
    where every pair would need about 100 GB."""
    from rl.memory import evaluation_bytes

    region = Scenario(num_uavs=20000, num_sensors=100000, area=31623.0)
    pairs = Matching().pairs_per_uav(region)
    assert evaluation_bytes(region, 1, pairs_per_uav=pairs) < 8 * 2**30
    assert evaluation_bytes(region, 1) > 80 * 2**30
    assert Matching().pairs_per_uav(Scenario()) == Scenario().num_sensors  # dense: every pair


# Not the Whittle forms: they score every pair of a sensor refreshed a slot ago alike (h = 1
# scores 1 whatever the link, up to the cap k p h), so which of the tied optima each path
# picks is a tie-break. (A pair whose link underflows to 0 scores 0 on both paths:
# tests/test_indices.py.)
@pytest.mark.parametrize("name", ["linear", "maxweight"])
def test_sparse_matching_scores_by_the_registry_weight(name):
    """The sparse path scores pairs by the weight's own pair form (rl.indices.pair_score):
    with every link admitted it chooses as the dense assignment on that weight's scores, the
    later rounds included (I > J)."""
    from rl.indices import make_weight, pair_score

    for i, j in ((12, 60), (25, 20)):
        core = _core(i, j, 1500.0, seed=5)
        weight = make_weight(name)
        matcher = SparseMatcher(core, 0.0, pair_score(name, core))
        for _ in range(4):
            link = core.p_link(core.distances())
            dense = matching_schedule(weight.score(core, link), link)
            assert np.array_equal(matcher.schedule(core), dense)
            core.step(np.zeros(dense.shape), np.zeros(dense.shape), dense)


def test_the_spatial_order_is_a_permutation_that_keeps_neighbours_near():
    """spatial_order: every point once; points in one strip come in one run, swept along x
    (so the sensors a run of UAVs reaches lie in a few short stretches of the order)."""
    from rl.sparse_assignment import spatial_order

    pts = np.random.default_rng(1).uniform(0.0, 1000.0, (500, 2))
    order = spatial_order(pts, 100.0)
    assert np.array_equal(np.sort(order), np.arange(500))
    strips = np.floor(pts[order, 1] / 100.0)
    assert np.all(np.diff(strips) >= 0)  # strip by strip, bottom to top
    first = pts[order][strips == 0, 0]
    second = pts[order][strips == 1, 0]
    assert np.all(np.diff(first) >= 0) and np.all(np.diff(second) <= 0)  # boustrophedon
