"""Config groups without repetition: the shared timestep knob, score variants by defaults."""

from omegaconf import OmegaConf

from gen2sm.config import compose, instantiate_node
from gen2sm.scores.base import Score


def _plain(cfg):
    return OmegaConf.to_container(cfg, resolve=True)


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
