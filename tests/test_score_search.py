"""A score can say which search suits it; a search the user names always wins; the score at the returned pose."""

import pytest

from gen2sm.config import compose


def test_one_side_brings_its_search_unless_one_is_named():
    # the score comes after the preset: its choice wins over the preset's (paper: grid_sgd, demo: grid)
    for preset in ("paper", "light", "demo"):
        assert list(compose(preset, ["score=one_side"]).search.strategies) == ["grid", "cma", "trust"], preset
    assert list(compose("paper", ["score=one_side", "search=grid_sgd"]).search.strategies) == ["grid", "sgd"]
    assert list(compose("paper", ["score=two_side"]).search.strategies) == ["grid", "sgd"]  # the paper preset's
    assert list(compose("light", ["score=two_side"]).search.strategies) == ["grid", "trust"]  # the default
    assert list(compose("demo", ["score=two_side"]).search.strategies) == ["grid"]  # the demo preset's own choice
    assert list(compose("light", ["search=grid_trust"]).search.strategies) == ["grid", "trust"]
    # what each brings: one-side's narrow basins get the azimuth round at every coarse elevation and a
    # cautious model restart; two-side's half-view gradients restart the model after every rejection
    one, two = compose("light", ["score=one_side"]).search.strategies, compose("light", []).search.strategies
    assert one.grid.refine_all_elevations and one.grid.refine_alternatives and one.trust.reset_cos == 0.5
    assert not two.grid.get("refine_all_elevations", False) and two.trust.reset_cos == 1.0


def test_pose_score_is_the_loss_at_the_returned_pose_on_all_terms():
    import torch

    from gen2sm import Gen2SM
    from gen2sm.data.synthetic import Renderer, load_mesh
    from gen2sm.images import load_view

    with Renderer(load_mesh("duck"), size=64) as r:
        ref, query = load_view(r.render(30.0, 10.0)), load_view(r.render(25.0, 70.0))
    ref = ref.with_elevation(ref.meta["looked_at_viewpoint"]["elevation"])
    query = query.with_elevation(query.meta["looked_at_viewpoint"]["elevation"])
    est = Gen2SM.from_config("light", ["backbone=oracle", "backbone.mesh=duck", "backbone.render_size=64",
                                       "backbone.resolution=16", "n_views=4", "progress=false"])
    state = est.prepare_reference(ref)
    pose = est.estimate(state, query)
    objective = est.score.objective(est.backbone, state, query)
    t = lambda v: torch.tensor([v], dtype=torch.float64)  # noqa: E731
    again = float(objective(t(pose.elevation), t(pose.azimuth), t(pose.d_radius))[0])
    assert pose.score == pytest.approx(again, rel=1e-6)
    assert pose.search_loss is not None and pose.score != pose.search_loss  # SGD's last pre-step loss is another number
