"""The next demo pair is pre-registered: a seeded rule on held-out objects, reproduced exactly."""

import pytest

from gen2sm.demo import HELD_OUT_DEMO_PAIR, held_out_demo_pair


def test_the_pre_registered_pair_is_what_its_rule_gives():
    assert held_out_demo_pair(0) == HELD_OUT_DEMO_PAIR
    seed = int(HELD_OUT_DEMO_PAIR["object"].split(":")[1])
    assert seed >= 300000  # outside the training (0..619), diagnosis and benchmark (100000+) objects
    assert 60.0 <= HELD_OUT_DEMO_PAIR["viewpoint_change"] <= 90.0


def test_the_rule_refuses_an_impossible_range():
    with pytest.raises(ValueError, match="no pair"):
        held_out_demo_pair(0, objects=1, change=(179.0, 180.0))


def test_the_demo_runs_the_pre_registered_pair():
    from gen2sm.demo import DEMO_PAIR

    assert all(DEMO_PAIR[k] == HELD_OUT_DEMO_PAIR[k] for k in ("object", "reference", "query", "render_size"))
