"""One rule for inert options (issue 36, row 11): an option or setting given where it does
nothing exits 2 with one line naming what would make it act, as guide_solution with
guide = none already did."""

from __future__ import annotations

import pytest

from compare.cli import main as compare_main
from mfg.runs.config import UserInputError
from rl.cli import main as train_main
from rl.train_config import PPOConfig
from tests.test_seeds_provenance import PLAN
from tests.tiny_runs import one_line_error


@pytest.mark.parametrize(("kw", "words"), [
    ({"guide": "none", "guide_teacher": "flight"},
     ("guide_teacher", "ppo.guide including 'warm' or 'kl'")),
    ({"guide": "none", "guide_coef": 2.0}, ("guide_coef", "'kl'")),
    ({"guide": "none", "guide_anneal": 10}, ("guide_anneal", "'kl'")),
    ({"guide": "none", "guide_bc_steps": 3}, ("guide_bc_steps", "'warm'")),
    ({"guide": "none", "guide_value_weight": 2.0}, ("guide_value_weight", "'value'")),
    ({"guide": "kl", "guide_solution": "x", "guide_bc_episodes": 3}, ("guide_bc_episodes",
                                                                       "'warm'")),
    ({"guide": "kl", "guide_solution": "x", "guide_flight_speed": 0.5},
     ("guide_flight_speed", "guide_teacher = 'flight'")),
    ({"guide": "warm+warm", "guide_solution": "x"}, ("'warm' twice",)),
])
def test_a_guide_setting_that_does_nothing_is_refused(kw, words):
    with pytest.raises(UserInputError) as err:
        PPOConfig(**kw)
    for w in words:
        assert w in str(err.value), str(err.value)


def test_the_settings_where_they_act_are_accepted():
    # under the default 'auto' the teacher search may choose warm+kl: its settings are kept
    PPOConfig(guide_coef=2.0, guide_teacher="flight", guide_flight_speed=0.5)
    PPOConfig(guide="kl", guide_solution="x", guide_coef=2.0, guide_anneal=10)
    PPOConfig(guide="kl", guide_teacher="flight", guide_flight_speed=0.5)
    PPOConfig(guide="warm+value", guide_solution="x", guide_bc_steps=3, guide_value_weight=2.0)


def test_train_rl_names_the_ppo_setting(tmp_path, capsys):
    assert train_main(["--algo", "mfhppo", "--set", "ppo.guide=none", "--set",
                       "ppo.guide_coef=3", "--out",
                       str(tmp_path / "x"), "--no-progress"]) == 2
    one_line_error(capsys, "ppo.guide_coef = 3.0 does nothing here", "'kl'")
    assert not (tmp_path / "x").exists()


def test_a_lookahead_horizon_without_lookahead_motion_is_refused(tmp_path, capsys):
    assert compare_main(["evaluate-mfg", "--solution", str(tmp_path / "none"),
                         "--lookahead-horizon", "3", "--out", str(tmp_path / "x")]) == 2
    one_line_error(capsys, "--lookahead-horizon 3 does nothing", "--motion lookahead")


def test_more_seeds_than_the_plan_has_are_refused(tmp_path, capsys):
    plan = tmp_path / "plan.toml"
    plan.write_text(PLAN.format(episodes=2), encoding="utf-8")
    assert compare_main(["seeds", str(plan), "--num-seeds", "99", "--out",
                         str(tmp_path / "x")]) == 2
    one_line_error(capsys, "--num-seeds = 99 does nothing beyond the plan's 2 seeds")
    assert not (tmp_path / "x").exists()
