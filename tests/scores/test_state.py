"""The prepared state: the intermediate views as a typed attribute, over the same stored tensors."""

import pytest
import torch
from _toy import ToyBackbone, toy_view

from gen2sm import geometry
from gen2sm.generators import BackboneGenerator
from gen2sm.scores import IntermediateViews, OneSideScore, ReferenceState, TwoSideScore


def test_the_intermediate_views_are_a_typed_attribute(tmp_path):
    bb = ToyBackbone()
    state = TwoSideScore(generator=BackboneGenerator(n_views=6)).prepare_reference(bb, toy_view(30.0, 40.0), 30.0)
    views = state.views
    assert isinstance(views, IntermediateViews) and len(views) == 6 == state.n_views
    el, az = geometry.fibonacci_viewpoints(6)
    assert torch.equal(views.elevation, el) and torch.equal(views.azimuth, az)
    assert views.images is state.tensors["views.image"] and views.images.dtype == torch.uint8
    assert torch.equal(views.x0, state.tensors["views.x0"])
    assert torch.equal(views.cond["viewpoint"], state.tensors["views.cond.viewpoint"])
    assert views.meta == state.info["views"]["meta"]
    assert views.state_tensors().keys() == {k for k in state.tensors if k.startswith("views.")}
    loaded = ReferenceState.load(state.save(tmp_path / "s"))
    assert torch.equal(loaded.views.x0, views.x0) and torch.equal(loaded.views.azimuth, views.azimuth)
    moved = views.to("cpu")
    assert moved.x0.dtype == torch.float32 and len(moved.cond) == 6


def test_a_state_without_intermediate_views():
    bb = ToyBackbone()
    state = OneSideScore().prepare_reference(bb, toy_view(30.0, 40.0), 30.0)
    assert state.views is None and state.n_views == 0
    assert set(state.tensors) == {"reference.cond.viewpoint"} and state.info == {"config": OneSideScore().identity()}


def test_generate_at_absolute_viewpoints_gives_the_deltas():
    bb = ToyBackbone()
    cond = bb.encode(None, [{"viewpoint": {"elevation": 20.0, "azimuth": 0.0, "radius": 1.8}}])
    out = bb.generate_at(cond, 20.0, [35.0, 5.0], [90.0, 270.0], cond_azimuth=30.0, steps=7)
    gen = bb.generated[-1]
    torch.testing.assert_close(gen["d_elevation"], torch.deg2rad(torch.tensor([15.0, -15.0])))
    torch.testing.assert_close(gen["d_azimuth"], torch.deg2rad(torch.tensor([60.0, 240.0])))
    torch.testing.assert_close(gen["cond_elevation"], torch.deg2rad(torch.tensor([20.0, 20.0])))
    assert gen["steps"] == 7 and len(out.meta) == 2
    with pytest.raises(ValueError, match="conditions for 3 viewpoints"):
        bb.generate_at(cond.select(torch.zeros(2, dtype=torch.int64)), 20.0, [1.0, 2.0, 3.0], [0.0, 0.0, 0.0])
    with pytest.raises(ValueError, match="same length"):
        bb.generate_at(cond, 20.0, [1.0, 2.0], [0.0])
