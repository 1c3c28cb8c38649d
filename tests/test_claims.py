"""The paper's claims (compare/pages/claims.py): each tested only where its runs exist, the
reduction
and its CI computed over seeds, the verdict read from the CI (``mfaoi-compare claims`` over
seeds folders is tested in test_seeds.py, on its tiny folder)."""

import numpy as np
import pytest

from compare.pages.claims import Sample, claim_rows, claims_csv, claims_markdown, verdict
from compare.stats import Interval, iqm


def sample(method, scores, num_uavs=20, num_sensors=100, source="a", episodes=400,
           layout="uniform"):
    learner = method in ("mfhppo", "madqn", "mappo")
    return Sample(source, (("num_uavs", num_uavs), ("num_sensors", num_sensors)), method,
                  np.asarray(scores, dtype=float), episodes if learner else 0,
                  context=(("layout", layout),))


def by_claim(rows, start):
    return [r for r in rows if r.claim.startswith(start)]


def test_the_swarm_drop_pairs_two_scenarios_over_their_seeds():
    one = [10.0, 10.5, 9.5, 10.2, 9.8]
    thirty = [5.0, 5.2, 4.8, 5.1, 4.9]
    rows = claim_rows([sample("mfhppo", one, num_uavs=1), sample("mfhppo", thirty, num_uavs=30,
                                                                 source="b")])
    (row,) = by_claim(rows, "AoI drop from I = 1 to I = 30, MF-HPPO")
    assert row.ours.value == pytest.approx(1 - iqm(np.array(thirty)) / iqm(np.array(one)))
    assert row.ours.low < row.ours.value < row.ours.high  # both sides resampled
    assert row.paper == 0.61 and row.verdict == "refuted"  # about 50%: the CI lies below 61%
    assert row.source == "a → b" and row.runs == "5 / 5"
    # MADQN did not run at either size: its drop is listed as not testable
    (madqn,) = by_claim(rows, "AoI drop from I = 1 to I = 30, MADQN")
    assert madqn.ours is None and madqn.verdict.startswith("not testable")


def test_a_claim_is_tested_only_at_its_scenario():
    at400 = [sample("mfhppo", [6.0, 6.1, 5.9], num_sensors=400),
             sample("rstd", [10.0] * 3, num_sensors=400),
             sample("madqn", [7.0, 7.4, 7.2], num_sensors=400)]
    rows = claim_rows(at400)
    (fig3b,) = by_claim(rows, "MF-HPPO below RSTD (Fig. 3b)")
    assert fig3b.where == "I = 20, J = 400" and fig3b.ours.value == pytest.approx(0.4)
    assert fig3b.verdict == "exceeded"  # every resample is above 38%... or holds it
    (abstract,) = by_claim(rows, "MF-HPPO below MADQN (abstract")
    assert abstract.ours is None  # the abstract's claim is made at J = 100
    # runs of another folder are never paired with these
    rows = claim_rows([sample("mfhppo", [6.0, 6.1], num_sensors=400, source="x"),
                       sample("rstd", [10.0, 10.0], num_sensors=400, source="y")])
    assert by_claim(rows, "MF-HPPO below RSTD (Fig. 3b)")[0].ours is None


@pytest.mark.parametrize("ci, paper, runs, expected", [
    (Interval(0.5, 0.44, 0.57), 0.45, 5, "reproduced"),
    (Interval(0.65, 0.64, 0.66), 0.57, 5, "exceeded"),
    (Interval(0.2, 0.1, 0.3), 0.45, 5, "refuted"),
    (Interval(0.2, 0.1, 0.3), None, 5, "lower AoI (significant)"),
    (Interval(-0.2, -0.3, -0.1), None, 5, "higher AoI (significant)"),
    (Interval(0.0, -0.1, 0.1), None, 5, "level (CI holds 0)"),
    (Interval(0.5, 0.5, 0.5), 0.45, 1, "no CI (one training seed)"),
])
def test_verdicts(ci, paper, runs, expected):
    assert verdict(ci, paper, runs) == expected


def test_pages_hold_every_row():
    rows = claim_rows([sample("mfhppo", [5.0, 5.2, 4.9]), sample("madqn", [9.0, 9.5, 10.0])])
    md = claims_markdown(rows)
    assert md.count("\n| ") == len(rows) + 1  # the header and one line per row
    csv = claims_csv(rows).splitlines()
    assert len(csv) == len(rows) + 1 and csv[0].startswith("claim,scenario,paper,unit,ours")


def test_runs_of_other_settings_are_never_compared():
    """Another layout (or any other setting) is another experiment: no pair, no drop."""
    rows = claim_rows([sample("mfhppo", [5.0, 5.1], layout="normal"),
                       sample("greedy", [4.0, 4.0], layout="uniform"),
                       sample("mfhppo", [30.0, 31.0], num_uavs=1, layout="uniform"),
                       sample("mfhppo", [3.0, 3.1], num_uavs=30, layout="normal")])
    assert by_claim(rows, "MF-HPPO below greedy") == []  # our rows are listed only when tested
    assert by_claim(rows, "AoI drop from I = 1 to I = 30, MF-HPPO")[0].ours is None


def test_a_baseline_learner_with_one_seed_gets_no_verdict():
    rows = claim_rows([sample("mfhppo-hover", [5.0, 5.1, 5.2]), sample("mappo", [30.0])])
    (row,) = by_claim(rows, "discrete variant: ours below BenchMARL MAPPO (")
    assert row.runs == "3 / 1" and row.verdict == "no CI (one training seed)"


def test_an_up_to_claim_is_judged_where_ours_is_largest():
    rows = claim_rows([sample("mfhppo", [33.0, 33.1], num_uavs=1),
                       sample("rstd", [37.5, 37.5], num_uavs=1),
                       sample("mfhppo", [3.6, 3.7], num_uavs=30, source="b"),
                       sample("rstd", [10.4, 10.4], num_uavs=30, source="b")])
    small, large = by_claim(rows, "MF-HPPO below random, RSTD (abstract")
    assert large.where == "I = 30, J = 100" and large.verdict == "exceeded"  # ~65% > 57%
    assert small.verdict.startswith("below the largest")


def test_convergence_of_curves_too_short_to_show_it_is_said_not_skipped():
    """A run of under 10 training iterations has no convergence episode: its row says so."""
    from dataclasses import replace

    def run(start):  # training AoI falling to 5 s and staying there
        return tuple((8.0 * (k + 1), max(5.0, start - k)) for k in range(40))

    long = replace(sample("mfhppo", [5.0, 5.1, 4.9]), curves=(run(12), run(13), run(14)))
    short = replace(sample("mfhppo", [5.0, 5.1], source="b", num_uavs=30),
                    curves=(run(12)[:5], run(13)[:5]))
    rows = by_claim(claim_rows([long, short]), "MF-HPPO converges within 200")
    (ok,) = [r for r in rows if r.source == "a"]
    (bad,) = [r for r in rows if r.source == "b"]
    # the 10-iteration average is within 5% of 5 s from iteration 16, 17, 18 on
    assert ok.ours is not None and ok.ours.value == pytest.approx(136.0)
    assert ok.verdict == "reproduced"
    assert bad.ours is None and bad.verdict.startswith("not testable")


def test_the_floor_rules_rows_are_tested_where_their_runs_exist():
    """The matching heuristic (docs/model.md §4b) and the peer at our batch (issue 22) get our rows:
    a learner level with matching gets 'level', a peer above ours 'lower AoI'."""
    runs = [sample("mfhppo", [3.63, 3.64, 3.62, 3.63, 3.65]),
            sample("matching", [3.63] * 5),
            sample("mfhppo-hover", [5.1, 5.2, 5.15, 5.18, 5.12]),
            sample("mappo-matched", [11.0, 11.3, 11.1, 10.9, 11.2], episodes=150)]
    rows = claim_rows(runs, untested=False)
    (matching,) = by_claim(rows, "MF-HPPO below the matching heuristic")
    assert matching.verdict == "level (CI holds 0)" and matching.where == "I = 20, J = 100"
    (peer,) = by_claim(rows, "discrete variant: ours below BenchMARL MAPPO at our batch (")
    assert peer.verdict == "lower AoI (significant)" and peer.ours.value > 0.5
    # IPPO at our batch did not run: no row (a row the paper lacks is not listed as untested)
    assert not by_claim(rows, "discrete variant: ours below BenchMARL IPPO at our batch")
