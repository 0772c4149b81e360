"""Gen2SM: prepare once, estimate many, save/load, rotation composition, bad input."""

import json

import pytest
import torch
from _toy import ToyBackbone, toy_view

from gen2sm import Gen2SM, PoseEstimate, ReferenceState, geometry
from gen2sm.generators import BackboneGenerator
from gen2sm.scores import TwoSideScore
from gen2sm.search import Chain, GridSearch, SGDRefine


@pytest.fixture()
def est():
    score = TwoSideScore(generator=BackboneGenerator(n_views=8), n_samples=1, n_samples_refine=1)
    search = Chain([GridSearch(), SGDRefine(iterations=4)])
    return Gen2SM(ToyBackbone(), score, search, progress=False)


def test_estimate_recovers_the_viewpoint_and_composes_the_rotation(est):
    ref = toy_view(30.0, 15.0, known_elevation=30.0)
    query = toy_view(50.0, 15.0 + 135.0)
    state = est.prepare_reference(ref)
    pose = est.estimate(state, query)
    assert isinstance(pose, PoseEstimate)
    assert pose.elevation == pytest.approx(50.0, abs=1.0) and pose.azimuth == pytest.approx(135.0, abs=1.0)
    expected = geometry.relative_rotation(30.0, pose.elevation, pose.azimuth, ref.rect, query.rect, upright="image")  # the default
    assert torch.allclose(pose.rotation, expected)
    assert pose.rotation.shape == (3, 3) and pose.rotation.dtype == torch.float64
    assert pose.reference_elevation == 30.0 and pose.rows > 0 and len(pose.trace) > 30
    json.dumps(pose.to_dict(trace=True))  # JSON-serialisable


def test_query_elevation_is_the_grid_init(est):
    state = est.prepare_reference(toy_view(30.0, 0.0), elevation=30.0)
    pose = est.estimate(state, toy_view(40.0, 60.0, known_elevation=35.0))
    coarse = {e.elevation for e in pose.trace if e.stage == "grid:coarse"}
    assert coarse == {5.0, 35.0, 65.0}
    pose = est.estimate(state, toy_view(40.0, 60.0))
    assert {e.elevation for e in pose.trace if e.stage == "grid:coarse"} == {0.0, 20.0, 40.0, 60.0}


def test_estimate_many_reuses_one_prepared_reference(est, tmp_path):
    ref = toy_view(20.0, 0.0, known_elevation=20.0)
    queries = [toy_view(10.0, 90.0), toy_view(40.0, 250.0)]
    poses = est.estimate_many(ref, queries)
    assert len(est.backbone.generated) == 1  # generated once
    assert [round(p.azimuth) for p in poses] == [90, 250]
    state = est.prepare_reference(ref)
    state.save(tmp_path / "state")
    from_folder = est.estimate(tmp_path / "state", queries[0])
    assert from_folder.azimuth == pytest.approx(poses[0].azimuth) and from_folder.elevation == pytest.approx(poses[0].elevation)
    assert isinstance(ReferenceState.load(tmp_path / "state"), ReferenceState)


def test_bad_input(est):
    with pytest.raises(ValueError, match="elevation of .* is unknown"):
        est.prepare_reference(toy_view(20.0, 0.0))
    with pytest.raises(ValueError, match="within \\[-90, 90\\]"):
        est.prepare_reference(toy_view(20.0, 0.0), elevation=100.0)
    with pytest.raises(ValueError, match="NovelViewBackbone"):
        Gen2SM(object(), est.score, est.search)
    with pytest.raises(ValueError, match="Score"):
        Gen2SM(est.backbone, object(), est.search)



def test_score_at_pose_off_saves_the_final_scoring_rows():
    def make(score_at_pose):
        score = TwoSideScore(generator=BackboneGenerator(n_views=8), n_samples=1)
        return Gen2SM(ToyBackbone(), score, Chain([GridSearch()]), progress=False, score_at_pose=score_at_pose)

    on, off = make(True), make(False)
    ref, query = toy_view(30.0, 15.0, known_elevation=30.0), toy_view(50.0, 150.0)
    a, b = on.estimate(on.prepare_reference(ref), query), off.estimate(off.prepare_reference(ref), query)
    assert (a.elevation, a.azimuth) == (b.elevation, b.azimuth)
    assert a.rows - b.rows == 2 * 8 * 1  # one candidate on every view, both directions, M = 1
    assert a.score >= 0 and b.score != b.score  # nan
    assert json.loads(json.dumps(b.to_dict()))["score"] is None  # valid JSON: null
    # the light and fast presets save those rows; paper and the default keep them
    from gen2sm.config import compose

    assert [bool(compose(p, ["backbone=tiny_random"]).score_at_pose) for p in ("light", "fast", "paper")] == [False, False, True]
    assert Gen2SM.from_config("fast", ["backbone=tiny_random", "n_views=2"]).score_at_pose is False
