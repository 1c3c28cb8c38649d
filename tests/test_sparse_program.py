"""The slot program over the arcs in range (mfg/sparse_program.py) is the dense program
(mfg/assignment_program.py): the same optimum, marginals and least prices; the class form's
model gives the same ages and gains on either; its sparse links are the dense ones."""

import numpy as np
import pytest

from mfg import matching, sparse_matching
from mfg.assignment_program import exact_assignment
from mfg.nash import make_problem, policy_flow
from mfg.solver_config import SolverConfig
from mfg.sparse_program import ClassBins, LinkRows, slack_rows, sparse_assignment
from mfg.sparse_simplex import solve_components
from mfg.sparse_start import block_tiles, class_tiles, start_arcs
from mfg.system.scenario import Scenario


def as_program(p: np.ndarray, per_class: int, removable: np.ndarray, cap: np.ndarray,
               supply: np.ndarray):
    """(links, bins, bin_class, supply, dense w) of the links p (rows, classes), ``per_class``
    bins per class with their removable ages and capacities."""
    bin_class = np.repeat(np.arange(p.shape[1]), per_class)
    ptr = np.concatenate([[0], np.cumsum((p > 0).sum(axis=1))]).astype(np.int64)
    r, c = np.nonzero(p)
    links = LinkRows(ptr, c.astype(np.int64), p[r, c])
    bins = ClassBins(np.arange(0, len(bin_class) + 1, per_class).astype(np.int64), removable,
                     cap)
    return links, bins, bin_class, supply, p[:, bin_class] * removable


def random_program(seed: int, rows: int = 7, classes: int = 20, per_class: int = 3,
                   reach: float = 0.4):
    """A program with the matching model's structure: w = p(row, class) x removable(bin),
    each row reaching a random ``reach`` share of the classes."""
    rng = np.random.default_rng(seed)
    p = rng.uniform(0.05, 1.0, (rows, classes)) * (rng.random((rows, classes)) < reach)
    bin_class = np.repeat(np.arange(classes), per_class)
    removable = rng.uniform(0.0, 30.0, len(bin_class))
    cap = rng.uniform(0.05, 1.0, len(bin_class))
    supply = rng.uniform(0.1, 2.0, rows) * (per_class * classes * 0.5 / rows) * rng.uniform(
        0.2, 1.5)
    return as_program(p, per_class, removable, cap, supply)


@pytest.mark.parametrize("seed", range(12))
def test_the_sparse_program_is_the_dense_one(seed):
    links, bins, bin_class, supply, w = random_program(seed)
    plan = sparse_assignment(links, bins, bin_class, supply)
    assert w[plan.row, plan.bin] == pytest.approx(plan.p * bins.removable[plan.bin])
    assert_the_dense_program(plan, w, supply, bins)


def assert_the_dense_program(plan, w, supply, bins):
    """``plan`` is the dense program's optimum: objective, a feasible plan, marginals, least
    prices."""
    pi, psi = exact_assignment(w, supply, bins.cap)
    sparse_pi = np.zeros_like(w)
    sparse_pi[plan.row, plan.bin] = plan.flow
    assert np.sum(sparse_pi * w) == pytest.approx(np.sum(pi * w), rel=1e-12)
    assert np.all(sparse_pi.sum(axis=1) <= supply * (1 + 1e-12))
    assert np.all(sparse_pi.sum(axis=0) <= bins.cap * (1 + 1e-12))
    # with continuous random data the optimum is unique, but for the polls of no weight (the
    # dense program's arcs out of range, an idle poll's equal)
    useful = np.where(w > 0, pi, 0.0)
    assert sparse_pi.sum(axis=1) == pytest.approx(useful.sum(axis=1), abs=1e-10)
    assert sparse_pi.sum(axis=0) == pytest.approx(useful.sum(axis=0), abs=1e-10)
    assert plan.psi == pytest.approx(psi, abs=1e-9)  # the least prices: unique


def line_program(seed: int, rows: int = 24, per_row: int = 3, per_class: int = 4,
                 reach: float = 2.5):
    """Rows (blocks) on a line, each reaching the classes within ``reach`` rows' widths
    (links falling with the distance), so that neighbouring rows share classes as the
    blocks of a large field do."""
    rng = np.random.default_rng(seed)
    classes = rows * per_row
    x_row = np.arange(rows) + 0.5
    x_cls = rng.uniform(0.0, rows, classes)
    d = np.abs(x_row[:, None] - x_cls[None, :])
    p = np.where(d < reach, np.exp(-d) * rng.uniform(0.8, 1.0, d.shape), 0.0)
    bin_class = np.repeat(np.arange(classes), per_class)
    removable = rng.uniform(0.0, 30.0, len(bin_class))
    cap = rng.uniform(0.05, 1.0, len(bin_class))
    supply = rng.uniform(0.5, 2.0, rows) * rng.uniform(0.5, 3.0)
    return as_program(p, per_class, removable, cap, supply)


@pytest.mark.parametrize("seed", range(10))
def test_a_cold_start_within_tiles_gives_the_dense_program(seed):
    """Rows cut into tiles (the first candidates, a class belonging to the tile of its
    heaviest row, keep to their tile; the generation then crosses): the full program's
    optimum and least prices, on rows along a line and on random programs."""
    links, bins, bin_class, supply, w = line_program(seed)
    tile = np.arange(links.rows) // 4  # 6 tiles of 4 rows
    plan = sparse_assignment(links, bins, bin_class, supply, row_tile=tile)
    assert_the_dense_program(plan, w, supply, bins)
    rng = np.random.default_rng(seed)
    links, bins, bin_class, supply, w = random_program(seed, rows=12)
    plan = sparse_assignment(links, bins, bin_class, supply,
                             row_tile=rng.integers(0, 3, links.rows))
    assert_the_dense_program(plan, w, supply, bins)


def test_the_first_candidates_keep_to_their_tiles():
    links, bins, bin_class, supply, _ = line_program(4)
    tile = np.arange(links.rows) // 4
    cls_tile = class_tiles(links.ptr, links.cls, links.p, tile, len(bins.ptr) - 1)
    heaviest = np.zeros(len(bins.ptr) - 1, np.int64)  # each class's row of largest link
    best = np.zeros(len(bins.ptr) - 1)
    for r in range(links.rows):
        k = slice(links.ptr[r], links.ptr[r + 1])
        better = links.p[k] > best[links.cls[k]]
        heaviest[links.cls[k][better]], best[links.cls[k][better]] = r, links.p[k][better]
    assert np.array_equal(cls_tile, tile[heaviest])
    rows, cols = start_arcs(links.ptr, links.cls, links.p, bins.ptr, bins.removable,
                            bins.cap, bins.top(), supply, 2.0, tile, cls_tile)
    assert len(rows) and np.all(tile[rows] == cls_tile[bin_class[cols]])
    untiled = start_arcs(links.ptr, links.cls, links.p, bins.ptr, bins.removable, bins.cap,
                         bins.top(), supply, 2.0, np.zeros(links.rows, np.int64),
                         np.zeros(len(bins.ptr) - 1, np.int64))
    assert np.any(tile[untiled[0]] != cls_tile[bin_class[untiled[1]]])  # tiles cut arcs


def test_blocks_are_cut_into_square_tiles():
    assert block_tiles(np.arange(100), 10, 10) is None  # one tile: none
    tiles = block_tiles(np.arange(144), 12, 5)  # 3 x 3 tiles, the last ones narrower
    grid = tiles.reshape(12, 12)
    assert grid[0, 0] == grid[4, 4] == 0 and grid[0, 5] == 1 and grid[5, 0] == 3
    assert grid[11, 11] == 8 and len(np.unique(tiles)) == 9


def test_a_shortfall_at_the_round_off_of_the_total_mass_is_no_slack():
    """A row's shortfall below 1e-12 of the program's total mass is the simplex's round-off
    (a 6.5e-11 one of 24,000 had priced unsaturated bins at 28 s); above it, slack."""
    supply = np.array([3.0, 3.0, 3.0])
    cap = np.full(1000, 24.0)  # 24,000 in all
    rows = np.array([0, 1, 2])
    flow = supply - np.array([0.0, 6.5e-11, 1e-6])
    assert list(slack_rows(rows, flow, supply, cap)) == [False, False, True]


def test_a_re_solve_keeps_the_components_without_new_arcs(monkeypatch):
    """Two programs side by side, new arcs in the second only: the re-solve solves the
    second's component alone and gives the full solve's optimum."""
    import scipy.linalg

    from mfg import sparse_simplex

    one, two = line_program(2), line_program(3)
    w = scipy.linalg.block_diag(one[4], two[4])
    supply, cap = np.concatenate([one[3], two[3]]), np.concatenate([one[1].cap, two[1].cap])
    rows, cols = np.nonzero(w > 0)
    weights = w[rows, cols]
    new = (rows >= one[4].shape[0]) & (np.arange(len(rows)) % 3 == 0)  # in the second
    first = solve_components(rows[~new], cols[~new], weights[~new], supply, cap, len(cap))
    flow = np.zeros(len(rows))
    flow[~new] = first[0]
    solved = []
    simplex = sparse_simplex.network_simplex
    monkeypatch.setattr(sparse_simplex, "network_simplex",
                        lambda r, *a: solved.append(len(r)) or simplex(r, *a))
    again = solve_components(rows, cols, weights, supply, cap, len(cap), (new, flow, first[1]))
    assert solved == [np.count_nonzero(rows >= one[4].shape[0])]
    first_half = rows < one[4].shape[0]
    assert np.array_equal(again[0][first_half], flow[first_half])
    full = solve_components(rows, cols, weights, supply, cap, len(cap))
    assert again[0] @ weights == pytest.approx(full[0] @ weights, rel=1e-12)


def test_a_warm_start_and_a_scarce_supply_give_the_same_program():
    """The last solve's arcs as the start (any arcs: the candidates only seed the
    generation), and a supply the bins cannot hold (every bin saturated, priced)."""
    links, bins, bin_class, supply, w = random_program(3)
    cold = sparse_assignment(links, bins, bin_class, supply)
    warm = sparse_assignment(links, bins, bin_class, supply * 1.01, (cold.row, cold.bin))
    pi, psi = exact_assignment(w, supply * 1.01, bins.cap)
    assert warm.objective(bins.removable) == pytest.approx(np.sum(pi * w), rel=1e-12)
    assert warm.psi == pytest.approx(psi, abs=1e-9)
    scarce = supply * 50
    pi, psi = exact_assignment(w, scarce, bins.cap)
    plan = sparse_assignment(links, bins, bin_class, scarce)
    assert plan.objective(bins.removable) == pytest.approx(np.sum(pi * w), rel=1e-12)
    assert plan.psi == pytest.approx(psi, abs=1e-9)
    assert np.count_nonzero(plan.psi) > 0.5 * bins.size


def test_the_class_form_gives_the_same_ages_and_gains_on_the_sparse_program(monkeypatch):
    """The class form's slot programs over the arcs in range (forced: no program is dense)
    against the dense programs, on the hovering population of a field wider than the radio
    range: the same ages and gains."""
    sc = Scenario(num_uavs=12, num_sensors=150, episode_slots=8, area=4000.0, seed=5)
    cfg = SolverConfig(n=16, polling="matching", jit=False, sensor_form="classes",
                       assignment_n=8)
    pr = make_problem(sc, cfg)
    assert isinstance(pr.ages.P, sparse_matching.SparseLinks)
    assert pr.ages.P.nnz < 0.9 * np.prod(pr.ages.P.shape)  # far cells are not stored
    zero = np.zeros((pr.steps, pr.grid.n, pr.grid.n))
    rho = policy_flow(pr, zero, zero).rho.reshape(pr.steps, -1)
    a_dense, g_dense = pr.ages.ages_and_gains(rho, pr.a0, pr.dt)
    monkeypatch.setattr(matching, "DENSE_PROGRAM_ENTRIES", 0)
    sparse = make_problem(sc, cfg).ages
    a_sparse, g_sparse = sparse.ages_and_gains(rho, pr.a0, pr.dt)
    assert a_sparse == pytest.approx(a_dense, rel=1e-9, abs=1e-9)
    assert g_sparse == pytest.approx(g_dense, rel=1e-9, abs=1e-12)
    again = sparse.ages_and_gains(rho, pr.a0, pr.dt)  # warm: the last solve's arcs
    assert again[1] == pytest.approx(g_dense, rel=1e-9, abs=1e-12)


def test_the_sparse_gains_scan_is_the_dense_one():
    rng = np.random.default_rng(2)
    P = rng.random((30, 12)) * (rng.random((30, 12)) < 0.5)
    removable = rng.uniform(0.0, 20.0, (12, 5)) * (rng.random((12, 5)) < 0.8)
    psi = rng.uniform(0.0, 3.0, (12, 5))
    import scipy.sparse as sp

    links = sparse_matching.SparseLinks.build(sp.csr_matrix(P), np.zeros(30, dtype=np.int64), 1)
    order = np.argsort(-P, axis=1, kind="stable").astype(np.int32)
    assert np.array_equal(links.gains(removable, psi),
                          matching.c_transform(P, order, removable, psi))
