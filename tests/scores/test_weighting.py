"""x0-space weighting of the denoising scores: each row's eps-MSE times (1 - abar_t) / abar_t."""

import pytest
import torch
from _toy import ToyBackbone, toy_view

from gen2sm.config import compose, instantiate_node
from gen2sm.generators import BackboneGenerator
from gen2sm.scores import OneSideScore, TwoSideScore
from gen2sm.scores.base import Score


@pytest.mark.parametrize("cls", [OneSideScore, lambda **kw: TwoSideScore(generator=BackboneGenerator(n_views=4), **kw)])
def test_x0_weighting_scales_each_timestep_by_its_inverse_snr(cls):
    bb = ToyBackbone()
    ref, query = toy_view(30.0, 40.0), toy_view(45.0, 120.0)
    el, az = torch.tensor([40.0, 45.0, 60.0]), torch.tensor([70.0, 80.0, 100.0])
    eps_score, x0_score = cls(n_samples=1), cls(n_samples=1, weighting="x0")
    loss_eps = eps_score.objective(bb, eps_score.prepare_reference(bb, ref, 30.0), query)(el, az)
    loss_x0 = x0_score.objective(bb, x0_score.prepare_reference(bb, ref, 30.0), query)(el, az)
    ab = float(bb.alphas_cumprod[400])
    torch.testing.assert_close(loss_x0, loss_eps * (1 - ab) / ab)
    assert x0_score.identity()["weighting"] == "x0" and "weighting" not in eps_score.identity()
    w = x0_score.sample_weights(bb, torch.tensor([400, 415]))
    torch.testing.assert_close(w, (1 - bb.alphas_cumprod[[400, 415]]) / bb.alphas_cumprod[[400, 415]])
    assert eps_score.sample_weights(bb, torch.tensor([400])) is None


def test_bad_weighting_and_zero_terminal_snr_are_refused():
    with pytest.raises(ValueError, match="weighting must be one of"):
        OneSideScore(weighting="snr")
    bb = ToyBackbone()
    bb._ab = bb._ab.clone()
    bb._ab[-1] = 0.0  # a zero-terminal-SNR schedule
    with pytest.raises(ValueError, match="undefined"):
        OneSideScore(weighting="x0").sample_weights(bb, torch.tensor([999]))


def test_the_weighting_knob_reaches_the_scores():
    for name in ("two_side", "one_side"):
        s = instantiate_node(compose("paper", [f"score={name}", "weighting=x0"]), "score", Score)
        assert s.weighting == "x0"
    assert instantiate_node(compose("paper"), "score", Score).weighting == "eps"
