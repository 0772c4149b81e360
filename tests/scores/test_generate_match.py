"""E2VG-style generate-and-match score."""

import pytest
import torch
from _tiny import small_unet
from _toy import ToyBackbone, toy_view

from gen2sm.backbones.pixel import PixelBackbone
from gen2sm.backbones.shipped import SHIPPED_SCHEDULER_CONFIG
from gen2sm.config import compose
from gen2sm.scores import GenerateMatchScore
from gen2sm.search import GridSearch
from gen2sm.search.base import Candidate


def test_the_truth_minimises_the_loss_of_an_exact_generator():
    score = GenerateMatchScore(steps=4, guidance=2.0)
    bb = ToyBackbone()
    state = score.prepare_reference(bb, toy_view(30.0, 0.0), 30.0)
    obj = score.objective(bb, state, toy_view(40.0, 100.0))
    loss = obj(torch.tensor([40.0, 40.0, 10.0]), torch.tensor([100.0, 160.0, 100.0]))
    assert float(loss[0]) < 1e-10 < float(loss[1]) and float(loss[0]) < float(loss[2])
    assert obj.rows == 3 * 8  # 4 steps x 2 (guidance) per candidate
    assert bb.generated[-1]["eta"] == 0.0 and bb.generated[-1]["steps"] == 4
    res = GridSearch().run(obj, Candidate(40.0, 0.0))
    assert abs(res.azimuth - 100.0) <= 5.0


def test_candidates_share_the_start_noise_and_are_not_differentiable():
    bb = PixelBackbone(small_unet(), pathways=("camera_rays", "camera_warp", "camera_film"), scheduler_config=SHIPPED_SCHEDULER_CONFIG)
    score = GenerateMatchScore(steps=2, guidance=1.0)
    ref, q = toy_view(30.0, 0.0), toy_view(40.0, 90.0)
    state = score.prepare_reference(bb, ref, 30.0)
    obj = score.objective(bb, state, q)
    loss = obj(torch.tensor([40.0, 10.0, 40.0]), torch.tensor([90.0, 0.0, 90.0]))
    assert float(loss[0]) == pytest.approx(float(loss[2]), abs=1e-7)  # common random numbers
    assert float((loss[0] - loss[1]).abs()) > 0 and obj.rows == 3 * 2
    with pytest.raises(ValueError, match="not differentiable"):
        obj.value_and_grad(torch.tensor([40.0]), torch.tensor([90.0]))
    with pytest.raises(ValueError, match="not differentiable"):
        obj(torch.tensor([40.0], requires_grad=True), torch.tensor([90.0]))


def test_config_and_bad_settings():
    cfg = compose("demo", ["score=generate_match", "search=grid", "score.steps=8"])
    assert cfg.score._target_ == "gen2sm.scores.GenerateMatchScore" and cfg.score.steps == 8
    with pytest.raises(ValueError, match="steps"):
        GenerateMatchScore(steps=0)
    with pytest.raises(ValueError, match="guidance"):
        GenerateMatchScore(guidance=0.5)
