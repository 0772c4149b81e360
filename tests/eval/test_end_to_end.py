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

from gen2sm.data.pairs import synthetic_pairs  # noqa: E402
from gen2sm.eval.synthetic import run_oracle_pairs, summarize  # noqa: E402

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
