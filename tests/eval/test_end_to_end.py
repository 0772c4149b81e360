"""Acceptance: the whole pipeline with the exact oracle backbone on rendered objects.

12 pairs from three procedural objects and the textured duck of pybullet_data, azimuth
differences stratified over 0-360 degrees, query elevations 0-60. Kept fast with 8 intermediate
views, 32-px pixel latents and unlit 128-px renders; ``benchmarks/oracle_accuracy.py`` runs the
full-size version. With a perfect model the remaining error is the method's own (the look-at warp's
roll) plus the search's resolution.
"""

import statistics

import pytest

pytest.importorskip("pyrender")
pytest.importorskip("pybullet_data")

from gen2sm.data.pairs import synthetic_pairs
from gen2sm.eval.synthetic import run_oracle_pairs, summarize

OBJECTS = ["procedural:0", "procedural:1", "procedural:2", "duck"]
PAIRS = synthetic_pairs(OBJECTS, queries_per_object=3, seed=0)


def check(results):
    errors = [r.rotation_error for r in results]
    print(summarize(results))
    assert len(results) == 12
    assert statistics.median(errors) < 3.0, errors
    assert max(errors) < 10.0, errors


def test_pairs_cover_the_range():
    d_az = sorted(p.azimuth_difference for p in PAIRS)
    assert d_az[0] < 60.0 and d_az[-1] > 300.0
    assert all(0.0 <= p.query[0] <= 60.0 for p in PAIRS)
    assert len({p.object for p in PAIRS}) == 4


def test_two_side_score_with_grid_then_sgd():
    # the paper preset (official defaults) at N = 8; the oracle's latent scale follows 0.4 / sqrt(N)
    results = run_oracle_pairs(PAIRS, "paper", ["n_views=8", "backbone.latent_scale=0.14", "backbone.lighting=flat"])
    check(results)


def test_one_side_score():
    results = run_oracle_pairs(PAIRS, "paper", ["score=one_side", "search=grid_cma_sgd", "backbone.lighting=flat"])
    check(results)


def test_light_preset_default_search_on_the_oracle():
    # the light preset's search (successive halving over the views ▸ bounded refinement) with the
    # image-upright reading of the camera: nothing calibrated to the loss scale (the default latent scale)
    results = run_oracle_pairs(PAIRS[::2], "light", ["n_views=8", "backbone.lighting=flat"])  # 6 pairs, 4 objects
    errors = [r.rotation_error for r in results]
    assert len(results) == 6 and statistics.median(errors) < 1.5 and max(errors) < 10.0, errors


@pytest.mark.slow
def test_rolled_queries_and_views_from_below():
    pairs = synthetic_pairs(["procedural:3", "duck"], queries_per_object=2, seed=5, query_elevation=(-40.0, 60.0),
                            query_roll=(-40.0, 40.0))
    assert any(p.query[0] < 0 for p in pairs)
    results = run_oracle_pairs(pairs, "light", ["n_views=8", "backbone.lighting=flat", "backbone.resolution=16", "roll=grid", "search=grid_trust",
                                                "roll.step=20", "generator.band=[-90,90]", "search.strategies.grid.schedule=sphere"],
                               known_query_elevation=True)
    errors = [r.rotation_error for r in results]
    assert statistics.median(errors) < 3.0 and max(errors) < 8.0, errors
    assert max(abs(r.roll_error) for r in results) < 5.0


def test_roll_search_recovers_a_rolled_query_one_side():
    from gen2sm import Gen2SM, geometry
    from gen2sm.images import load_view

    est = Gen2SM.from_config("light", ["backbone=oracle", "backbone.mesh=procedural:4", "backbone.lighting=flat",
                                       "backbone.render_size=64", "backbone.resolution=16", "score=one_side", "roll=grid",
                                       "progress=false"])
    r = est.backbone.renderer
    ref = load_view(r.render(25.0, 10.0))
    ref = ref.with_elevation(ref.meta["looked_at_viewpoint"]["elevation"])
    render = r.render(40.0, 130.0, roll=-22.0)
    query = load_view(render)
    query = query.with_elevation(query.meta["looked_at_viewpoint"]["elevation"])
    pose = est.estimate(est.prepare_reference(ref), query)
    truth = geometry.rotation_z(-22.0) @ geometry.viewpoint_to_rotation(40.0, 130.0) @ geometry.viewpoint_to_rotation(25.0, 10.0).T
    assert pose.roll == pytest.approx(-22.0, abs=2.0)
    assert float(geometry.rotation_error(pose.rotation, truth)) < 3.0
    assert pose.to_dict()["roll"] == pose.roll
    without = Gen2SM.from_config("light", ["backbone=oracle", "backbone.mesh=procedural:4", "backbone.lighting=flat",
                                           "backbone.render_size=64", "backbone.resolution=16", "score=one_side",
                                           "progress=false"])
    plain = without.estimate(without.prepare_reference(ref), query)
    assert plain.roll == 0.0 and float(geometry.rotation_error(plain.rotation, truth)) > 10.0  # a roll it cannot represent
