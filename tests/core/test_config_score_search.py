"""A score can say which search suits it; a search the user names always wins; the score at the returned pose."""

import pytest

from gen2sm.config import compose


def test_one_side_brings_its_search_unless_one_is_named():
    # the score comes after the preset: its choice wins over the preset's (paper: grid_sgd, demo: grid)
    for preset in ("paper", "light", "demo"):
        assert list(compose(preset, ["score=one_side"]).search.strategies) == ["grid", "cma", "trust"], preset
    assert list(compose("paper", ["score=one_side", "search=grid_sgd"]).search.strategies) == ["grid", "sgd"]
    assert list(compose("paper", ["score=two_side"]).search.strategies) == ["grid", "sgd"]  # the paper preset's
    assert list(compose(None, ["score=two_side"]).search.strategies) == ["grid", "trust"]  # the default
    assert list(compose("light", ["score=two_side"]).search.strategies) == ["grid", "trust"]  # the light preset's
    assert list(compose("demo", ["score=two_side"]).search.strategies) == ["grid"]  # the demo preset's own choice
    assert list(compose("light", ["search=grid_trust"]).search.strategies) == ["grid", "trust"]
    # what each brings: one-side's narrow basins get the azimuth round at every coarse elevation and a
    # cautious model restart; two-side's half-view gradients restart the model after every rejection
    one, two = compose("light", ["score=one_side"]).search.strategies, compose(None, []).search.strategies
    assert one.grid.refine_all_elevations and one.grid.refine_alternatives and one.trust.reset_cos == 0.5
    assert not two.grid.get("refine_all_elevations", False) and two.trust.reset_cos == 1.0


def test_pose_score_is_the_loss_at_the_returned_pose_on_all_terms():
    pytest.importorskip("pyrender")
    import torch

    from gen2sm import Gen2SM
    from gen2sm.data.synthetic import Renderer, load_mesh
    from gen2sm.images import load_view

    with Renderer(load_mesh("duck"), size=64) as r:
        ref, query = load_view(r.render(30.0, 10.0)), load_view(r.render(25.0, 70.0))
    ref = ref.with_elevation(ref.meta["looked_at_viewpoint"]["elevation"])
    query = query.with_elevation(query.meta["looked_at_viewpoint"]["elevation"])
    est = Gen2SM.from_config("light", ["backbone=oracle", "backbone.mesh=duck", "backbone.render_size=64",
                                       "backbone.resolution=16", "n_views=4", "progress=false", "score_at_pose=true"])
    state = est.prepare_reference(ref)
    pose = est.estimate(state, query)
    objective = est.score.objective(est.backbone, state, query)
    t = lambda v: torch.tensor([v], dtype=torch.float64)  # noqa: E731
    again = float(objective(t(pose.elevation), t(pose.azimuth), t(pose.d_radius))[0])
    assert pose.score == pytest.approx(again, rel=1e-6)
    assert pose.search_loss is not None and pose.score != pose.search_loss  # SGD's last pre-step loss is another number


def test_generate_match_brings_a_search_it_can_run_in_every_preset():
    for preset in ("paper", "light", "demo"):
        cfg = compose(preset, ["score=generate_match"])
        assert list(cfg.search.strategies) == ["grid"], preset
    # ... and it runs end to end (it failed with the default grid_trust: no gradient)
    from _toy import ToyBackbone, toy_view

    from gen2sm import Gen2SM
    from gen2sm.config import instantiate_node
    from gen2sm.scores.base import Score
    from gen2sm.search.base import SearchStrategy

    cfg = compose("light", ["score=generate_match", "score.steps=2", "score.guidance=1.0"])
    est = Gen2SM(ToyBackbone(), instantiate_node(cfg, "score", Score), instantiate_node(cfg, "search", SearchStrategy), progress=False)
    pose = est.estimate(est.prepare_reference(toy_view(30.0, 0.0, known_elevation=30.0)), toy_view(40.0, 100.0))
    assert abs(pose.azimuth - 100.0) <= 5.0


@pytest.mark.parametrize("search", ["grid_trust", "grid_sgd", "grid_cma_trust", "cma_sgd"])
def test_a_score_without_gradients_is_refused_with_a_gradient_search(search):
    with pytest.raises(ValueError, match=r"no gradient in the pose.*use a search without a gradient stage: search=grid"):
        compose("light", ["score=generate_match", f"search={search}"])
    compose("light", ["score=generate_match", "search=grid"])  # what it brings composes
    compose("light", ["score=two_side", f"search={search}"])  # a differentiable score takes any


def test_the_estimator_refuses_the_same_pair_when_built_directly():
    from _toy import ToyBackbone

    from gen2sm import Gen2SM
    from gen2sm.scores import GenerateMatchScore
    from gen2sm.search import Chain, GridSearch, SGDRefine, TrustRegionRefine

    assert not Chain([GridSearch()]).uses_gradient and Chain([GridSearch(), TrustRegionRefine()]).uses_gradient
    for refine in (SGDRefine(), TrustRegionRefine()):
        with pytest.raises(ValueError, match="no gradient in the pose"):
            Gen2SM(ToyBackbone(), GenerateMatchScore(), Chain([GridSearch(), refine]))
    Gen2SM(ToyBackbone(), GenerateMatchScore(), Chain([GridSearch()]))


def test_sgd_lr_scale_of_the_objective_multiplies_the_angle_rate_only():
    """One-side's single residual: its objective scales the official rate by 64 (the radius rate stays)."""

    from gen2sm.search import Candidate, SGDRefine

    class Linear:
        n_terms, rows = 1, 0

        def __init__(self, scale):
            if scale is not None:
                self.sgd_lr_scale = scale

        def __call__(self, el, az, dr=None, terms=None):
            return 1e-3 * (el + 2.0 * az) + 1e-2 * (dr if dr is not None else 0.0)

    def step(scale):
        res = SGDRefine(iterations=1, lr=1400.0, lr_radius=1.0).run(Linear(scale), Candidate(30.0, 10.0))
        return res.elevation - 30.0, res.azimuth - 10.0, res.d_radius

    plain, scaled = step(None), step(64.0)
    assert plain[:2] == pytest.approx((-1.4, -2.8)) and plain[2] == pytest.approx(-0.01)
    assert scaled[0] == pytest.approx(-1.4 * 64) and scaled[2] == pytest.approx(-0.01)  # the radius step is not scaled
    from gen2sm.scores.one_side import OneSideObjective

    assert OneSideObjective.sgd_lr_scale == 64.0


def test_every_top_level_knob_is_read_by_something():
    """A knob at the top of the composed config is interpolated by some shipped option, or read by the estimator."""
    import re

    from gen2sm.config import CONFIG_DIR

    text = "\n".join(p.read_text() for p in CONFIG_DIR.rglob("*.yaml"))
    interpolated = set(re.findall(r"\$\{(?:oc\.select:)?([A-Za-z_][A-Za-z0-9_]*)", text))
    read_by_the_estimator = {"upright", "progress", "bounds", "score_at_pose"}  # Gen2SM.from_config
    for preset in (None, "paper", "light", "fast", "demo"):
        cfg = compose(preset)
        knobs = {k for k in cfg if k not in ("backbone", "score", "search", "elevation", "roll", "initializer", "masker")}
        assert knobs <= interpolated | read_by_the_estimator, (preset, knobs - interpolated - read_by_the_estimator)
