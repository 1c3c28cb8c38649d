"""The slot program over the arcs in range (mfg/sparse_program.py) is the dense program
(mfg/assignment_program.py): the same optimum, marginals and least prices; the class form's
model gives the same ages and gains on either; its sparse links are the dense ones."""

import numpy as np
import pytest

from mfg import matching, sparse_matching
from mfg.assignment_program import exact_assignment
from mfg.nash import make_problem, policy_flow
from mfg.solver_config import SolverConfig
from mfg.sparse_program import ClassBins, LinkRows, sparse_assignment
from mfg.system.scenario import Scenario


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
    ptr = np.concatenate([[0], np.cumsum((p > 0).sum(axis=1))]).astype(np.int64)
    r, c = np.nonzero(p)
    links = LinkRows(ptr, c.astype(np.int64), p[r, c])
    bins = ClassBins(np.arange(0, len(bin_class) + 1, per_class).astype(np.int64), removable,
                     cap)
    return links, bins, bin_class, supply, p[:, bin_class] * removable


@pytest.mark.parametrize("seed", range(12))
def test_the_sparse_program_is_the_dense_one(seed):
    links, bins, bin_class, supply, w = random_program(seed)
    pi, psi = exact_assignment(w, supply, bins.cap)
    plan = sparse_assignment(links, bins, bin_class, supply)
    sparse_pi = np.zeros_like(w)
    sparse_pi[plan.row, plan.bin] = plan.flow
    assert w[plan.row, plan.bin] == pytest.approx(plan.p * bins.removable[plan.bin])
    assert np.sum(sparse_pi * w) == pytest.approx(np.sum(pi * w), rel=1e-12)
    # the plan is feasible; with continuous random data the optimum is unique, but for the
    # polls of no weight (the dense program's arcs out of range, an idle poll's equal)
    assert np.all(sparse_pi.sum(axis=1) <= supply * (1 + 1e-12))
    assert np.all(sparse_pi.sum(axis=0) <= bins.cap * (1 + 1e-12))
    useful = np.where(w > 0, pi, 0.0)
    assert sparse_pi.sum(axis=1) == pytest.approx(useful.sum(axis=1), abs=1e-10)
    assert sparse_pi.sum(axis=0) == pytest.approx(useful.sum(axis=0), abs=1e-10)
    assert plan.psi == pytest.approx(psi, abs=1e-9)  # the least prices: unique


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
