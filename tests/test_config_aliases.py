"""Config groups without repetition: the shared timestep knob, score variants by defaults, deprecated names."""

import warnings

import pytest
from omegaconf import OmegaConf

from gen2sm.config import available, compose, instantiate_node
from gen2sm.scores.base import Score


def _plain(cfg):
    return OmegaConf.to_container(cfg, resolve=True)


def test_the_old_name_of_the_shipped_model_warns_and_composes_the_same():
    assert {"shipped", "zero123_tiny"} <= set(available("backbone"))
    with pytest.warns(DeprecationWarning, match="backbone=shipped"):
        old = compose("demo", ["backbone=zero123_tiny"])
    with warnings.catch_warnings():
        warnings.simplefilter("error", DeprecationWarning)
        new = compose("demo")
    assert _plain(old) == _plain(new) and "_deprecated_" not in old.backbone
    assert new.backbone._target_ == "gen2sm.backbones.zero123_tiny.load_tiny"


def test_two_side_paper_is_two_side_with_one_direction():
    a, b = _plain(compose("paper", ["score=two_side"])), _plain(compose("paper", ["score=two_side_paper"]))
    assert b["score"].pop("directions") == "query_to_view" and a["score"].pop("directions") == "both"
    assert a == b


def test_one_shared_timestep_range_reaches_every_denoising_score():
    for name in ("two_side", "two_side_paper", "one_side"):
        s = instantiate_node(compose("paper", [f"score={name}", "timestep_range=[0.5,0.6]"]), "score", Score)
        assert s.timestep_range == (0.5, 0.6)
    assert list(compose("paper").score.timestep_range) == [0.4, 0.43]
    gm = compose("demo", ["score=generate_match"])
    assert "timestep_range" not in gm.score and list(gm.timestep_range) == [0.55, 0.65]
    assert not hasattr(instantiate_node(gm, "score", Score), "timestep_range")


def test_only_the_one_side_score_sets_a_search_setting():
    assert compose("paper", ["score=two_side"]).refine_lr == compose("paper", ["score=generate_match"]).refine_lr == 1400.0
    assert compose("paper", ["score=one_side"]).refine_lr == 1400.0 * 64
