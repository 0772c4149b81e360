"""Config composer: presets, groups, overrides, plugins by _target_, clear errors."""

import os
import sys

import pytest
from _toy import ToyBackbone, toy_view

from gen2sm import Gen2SM
from gen2sm.config import compose, instantiate_node
from gen2sm.generators import BackboneGenerator
from gen2sm.scores import OneSideScore, Score, TwoSideScore
from gen2sm.search import Chain, CMASearch, GridSearch, SearchStrategy, SGDRefine

EXAMPLES = os.path.join(os.path.dirname(__file__), "..", "..", "examples", "plugins")


def test_paper_preset_is_the_official_default():
    cfg = compose("paper", ["backbone=oracle", "backbone.mesh=duck"])
    score = instantiate_node(cfg, "score", Score)
    search = instantiate_node(cfg, "search", SearchStrategy)
    assert isinstance(score, TwoSideScore)
    assert (score.generator.n_views, score.n_samples, score.n_samples_refine) == (64, 2, 2)
    assert score.directions == score.directions_refine == "both"
    assert score.timestep_range == (0.4, 0.43) and score.reference_input == "generation"
    assert isinstance(score.generator, BackboneGenerator) and score.generator.layout == "fibonacci"
    assert score.generator.generation == {"steps": 50, "guidance": 3.0, "eta": 1.0, "batch_size": 32}
    assert score.generator.reference_input == "generation" and score.generator.seed == score.seed == 0
    grid, sgd = search.strategies
    assert isinstance(search, Chain) and isinstance(grid, GridSearch) and isinstance(sgd, SGDRefine)
    assert grid.schedule == "official" and grid.final_elevation_offsets == (-15.0, 15.0)
    assert (sgd.iterations, sgd.lr, sgd.lr_radius, sgd.decay, sgd.decay_interval, sgd.interval) == (4, 1400.0, 1.0, 0.5, 2, 2)


def test_light_preset_and_overrides_reach_the_objects():
    cfg = compose("light", ["score.n_samples=3", "n_views=16", "search=cma_sgd", "search.strategies.sgd.lr=10",
                            "search.strategies.sgd.iterations=3"])
    score = instantiate_node(cfg, "score", Score)
    search = instantiate_node(cfg, "search", SearchStrategy)
    assert (score.generator.n_views, score.n_samples, score.n_samples_refine) == (16, 3, 1)
    assert isinstance(search.strategies[0], CMASearch) and search.strategies[1].lr == 10.0
    assert search.strategies[1].iterations == 3
    with pytest.raises(ValueError, match="unknown config key"):  # the SGD settings live in its stage, not at the top
        compose("light", ["search=cma_sgd", "refine_lr=10"])


def test_one_side_brings_its_search_and_keeps_the_official_sgd_rate():
    # one_side brings its own search (grid ▸ cma ▸ trust region) in every preset; with an SGD search the
    # configured rate is the official one, which its objective scales (test_sgd_lr_scale_of_the_objective)
    from gen2sm.search import TrustRegionRefine

    for preset in ("paper", "light", "demo"):
        search = instantiate_node(compose(preset, ["score=one_side"]), "search", SearchStrategy)
        assert [type(s) for s in search.strategies] == [GridSearch, CMASearch, TrustRegionRefine], preset
    assert instantiate_node(compose("paper", ["score=one_side", "search=grid_cma_sgd"]), "search", SearchStrategy).strategies[-1].lr == 1400.0
    s = instantiate_node(compose("paper", ["score=two_side_paper"]), "score", Score)
    assert s.directions == "query_to_view" and s.directions_refine == "both"
    assert isinstance(instantiate_node(compose("paper", ["score=one_side"]), "score", Score), OneSideScore)


def test_a_user_yaml_file_composes_with_the_shipped_groups(tmp_path):
    p = tmp_path / "mine.yaml"
    p.write_text(
        "defaults:\n  - /gen2sm\n  - _self_\nn_views: 12\nscore:\n  n_samples: 5\n"
    )
    cfg = compose(p)
    score = instantiate_node(cfg, "score", Score)
    assert (score.generator.n_views, score.n_samples) == (12, 5)


def test_errors_name_the_problem():
    with pytest.raises(ValueError, match="unknown config name 'fancy'.*paper"):
        compose("fancy")
    with pytest.raises(ValueError, match="unknown config key.*score.nope"):
        compose("paper", ["score.nope=1"])
    with pytest.raises(ValueError, match="unknown config option.*backbone/nope"):
        compose("paper", ["backbone=nope"])
    with pytest.raises(ValueError, match="KEY=VALUE"):
        compose("paper", ["n_views"])
    with pytest.raises(ValueError, match="does not exist"):
        compose("missing.yaml")
    with pytest.raises(ValueError, match="backbone.mesh"):
        Gen2SM.from_config("light", ["backbone=oracle"])  # the oracle needs a mesh
    with pytest.raises(ValueError, match="(?s)zero123-105000' does not exist.*gen2sm convert"):
        Gen2SM.from_config("light", ["weights_dir=/nonexistent"])  # default backbone, no weights here
    cfg = compose("paper", ["score._target_=collections.OrderedDict"])
    with pytest.raises(ValueError, match="does not implement"):
        instantiate_node(cfg, "score", Score)
    cfg = compose("paper", ["score._target_=no_such_module.Score"])
    with pytest.raises(ValueError, match="cannot build 'score'"):
        instantiate_node(cfg, "score", Score)
    cfg = compose("paper", ["generator.n_views=0"])
    with pytest.raises(ValueError, match="n_views"):
        instantiate_node(cfg, "score", Score)
    with pytest.raises(ValueError, match="unknown config option.*generator/nope"):
        compose("paper", ["generator=nope"])
    with pytest.raises(ValueError, match="generator.path"):
        Gen2SM.from_config("light", ["backbone=tiny_random", "generator=files"])  # the folder must be named
    with pytest.raises(ValueError, match="(?s)generator=files makes intermediate views.*uses none"):
        compose("light", ["score=one_side", "generator=files"])


def test_a_third_party_plugin_is_loaded_by_an_override(monkeypatch):
    monkeypatch.syspath_prepend(EXAMPLES)
    cfg = compose("light", ["score._target_=huber_score.HuberTwoSideScore", "+score.delta=0.5", "n_views=4"])
    score = instantiate_node(cfg, "score", Score)
    from huber_score import HuberTwoSideScore

    assert isinstance(score, HuberTwoSideScore) and score.delta == 0.5 and score.generator.n_views == 4
    # it runs end to end, and its loss differs from the plain score's
    bb = ToyBackbone()
    ref, query = toy_view(30.0, 0.0), toy_view(40.0, 90.0)
    plain = TwoSideScore(generator=BackboneGenerator(n_views=4), n_samples=1)
    st_h, st_p = score.prepare_reference(bb, ref, 30.0), plain.prepare_reference(bb, ref, 30.0)
    import torch

    el, az = torch.tensor([10.0]), torch.tensor([300.0])
    assert not torch.allclose(score.objective(bb, st_h, query)(el, az), plain.objective(bb, st_p, query)(el, az))
    est = Gen2SM(bb, score, instantiate_node(cfg, "search", SearchStrategy), progress=False)
    pose = est.estimate(st_h, query)
    assert abs(pose.elevation - 40.0) < 3 and abs(pose.azimuth - 90.0) < 3
    sys.modules.pop("huber_score", None)


def test_demo_preset_uses_the_shipped_model_and_its_timesteps():
    cfg = compose("demo")
    assert cfg.backbone._target_ == "gen2sm.backbones.shipped.load_shipped" and cfg.backbone.path is None
    assert cfg.n_views == 8 and list(cfg.score.timestep_range) == [0.55, 0.65]
    assert list(compose("demo", ["score=one_side"]).score.timestep_range) == [0.55, 0.65]


def test_the_bounded_refinement_is_the_default_but_in_the_paper_preset():
    from gen2sm.search import TrustRegionRefine

    from gen2sm.search import HalvingGridSearch

    for cfg in (compose(None), compose(None, ["score=two_side_paper"]), compose("light", ["search=grid_trust"])):
        search = instantiate_node(cfg, "search", SearchStrategy)
        grid, trust = search.strategies
        assert isinstance(trust, TrustRegionRefine) and trust.starts == 2 and trust.term_stride == 2
        assert grid.keep == 2 and grid.azimuth_rounds == ((-30.0, -15.0, 15.0, 30.0),)
        assert cfg.upright == "image"
    # search=halving_trust (a benchmark config) halves its coarse candidates over the views, then refines within the bounds
    bench = os.path.join(os.path.dirname(__file__), "..", "..", "benchmarks", "configs")
    halving, trust = instantiate_node(compose("light", ["search=halving_trust"], [bench]), "search", SearchStrategy).strategies
    assert isinstance(halving, HalvingGridSearch) and isinstance(trust, TrustRegionRefine) and trust.term_stride == 4
    # the light preset: the official grid with its final elevation round on 16 views, then the trust region
    light = compose("light")
    grid, trust = instantiate_node(light, "search", SearchStrategy).strategies
    assert isinstance(grid, GridSearch) and grid.final_elevation_offsets == (-15.0, 15.0) and light.n_views == 16
    paper = compose("paper")
    assert isinstance(instantiate_node(paper, "search", SearchStrategy).strategies[-1], SGDRefine) and paper.upright == "looked_at"
    assert [type(s).__name__ for s in instantiate_node(compose("demo"), "search", SearchStrategy).strategies] == ["GridSearch"]
    # a named search always wins over the preset's and the score's
    assert isinstance(instantiate_node(compose("paper", ["search=grid_trust"]), "search", SearchStrategy).strategies[-1], TrustRegionRefine)
    assert isinstance(instantiate_node(compose("light", ["search=grid_sgd"]), "search", SearchStrategy).strategies[-1], SGDRefine)


def test_roll_and_upright_reach_the_estimator():
    pytest.importorskip("trimesh")  # the oracle loads its mesh
    from gen2sm.search import RollSearch

    est = Gen2SM.from_config("light", ["backbone=oracle", "backbone.mesh=duck", "roll=grid", "roll.step=22.5"])
    assert isinstance(est.roll, RollSearch) and est.roll.step == 22.5 and est.upright == "image"
    assert Gen2SM.from_config("light", ["backbone=oracle", "backbone.mesh=duck"]).roll is None
    assert Gen2SM.from_config("paper", ["backbone=oracle", "backbone.mesh=duck"]).upright == "looked_at"
    with pytest.raises(ValueError, match="upright must be one of"):
        Gen2SM.from_config("light", ["backbone=oracle", "backbone.mesh=duck", "upright=sideways"])
    score = instantiate_node(compose("light", ["generator.band=[-90,90]", "search=grid_trust", "search.strategies.grid.schedule=sphere"]),
                             "score", Score)
    assert score.generator.band == (-90.0, 90.0)
