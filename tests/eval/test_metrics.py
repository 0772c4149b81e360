"""Pose metrics on hand-made errors: per-object averaging, strict thresholds, viewpoint-change bins."""

import json

import pytest
import torch

from gen2sm.eval.metrics import pose_metrics


def test_accuracy_is_averaged_over_objects_not_pairs():
    # object a: 4 pairs, all within 5°; object b: 1 pair at 50°
    m = pose_metrics([1, 2, 3, 4, 50], ["a"] * 4 + ["b"])
    assert m["pairs"] == 5 and m["objects"] == 2
    assert m["acc5"] == pytest.approx(0.5) and m["acc30"] == pytest.approx(0.5)  # (1 + 0) / 2
    assert m["pooled_acc5"] == pytest.approx(0.8)  # 4 of 5 pairs
    assert m["median"] == 3.0
    assert m["per_object"]["a"] == {"pairs": 4, "median": 2.5, "acc5": 1.0, "acc10": 1.0, "acc15": 1.0, "acc30": 1.0}
    assert m["per_object"]["b"]["acc30"] == 0.0


def test_thresholds_are_strict():
    m = pose_metrics([5.0, 10.0, 15.0, 30.0], ["a"] * 4)
    assert (m["acc5"], m["acc10"], m["acc15"], m["acc30"]) == (0.0, 0.25, 0.5, 0.75)


def test_viewpoint_change_bins_and_hard_subsets():
    errors = [2.0, 40.0, 10.0, 100.0, 20.0]
    objects = ["a", "a", "b", "b", "c"]
    changes = [10.0, 125.0, 130.0, 155.0, 180.0]
    m = pose_metrics(errors, objects, changes)
    bins = {(b["lo"], b["hi"]): b for b in m["by_change"]}
    assert bins[(0.0, 30.0)] == {"lo": 0.0, "hi": 30.0, "pairs": 1, "acc15": 1.0, "acc30": 1.0, "median": 2.0}
    assert bins[(30.0, 60.0)]["pairs"] == 0 and bins[(30.0, 60.0)]["acc30"] is None
    assert bins[(120.0, 150.0)]["pairs"] == 2 and bins[(150.0, 180.0)]["pairs"] == 2  # 180 falls in the last bin
    ge120, ge150 = m["change_at_least"]["120"], m["change_at_least"]["150"]
    assert ge120["pairs"] == 4
    # per object within δ ≥ 120: a {40} -> 0, b {10, 100} -> 0.5, c {20} -> 1: mean 0.5 at 30°
    assert ge120["acc30"] == pytest.approx(0.5) and ge120["acc15"] == pytest.approx(1 / 6)
    assert ge150["pairs"] == 2 and ge150["acc30"] == pytest.approx(0.5) and ge150["median"] == 60.0
    json.dumps(m)  # no NaN, all serialisable


def test_elevation_errors_skip_unknown_ones():
    m = pose_metrics([1.0, 2.0, 3.0], ["a", "b", "c"], elevation_errors=[-4.0, None, 2.0])
    assert m["elevation_pairs"] == 2 and m["elevation_median"] == 3.0 and m["elevation_mean"] == 3.0


@pytest.mark.parametrize("kwargs, match", [
    (dict(rotation_errors=[], objects=[]), "at least one pair"),
    (dict(rotation_errors=[1.0], objects=["a", "b"]), "one object per pair"),
    (dict(rotation_errors=[-1.0], objects=["a"]), "finite and >= 0"),
    (dict(rotation_errors=[float("nan")], objects=["a"]), "finite and >= 0"),
    (dict(rotation_errors=[1.0], objects=["a"], viewpoint_changes=[1.0, 2.0]), "viewpoint changes"),
    (dict(rotation_errors=[1.0], objects=["a"], viewpoint_changes=[1.0], change_bins=(0, 0)), "increasing"),
    (dict(rotation_errors=[1.0], objects=["a"], elevation_errors=[]), "elevation errors"),
])
def test_bad_input_is_named(kwargs, match):
    with pytest.raises(ValueError, match=match):
        pose_metrics(**kwargs)


def test_random_azimuth_errors_on_the_equator_are_the_azimuth_gaps():
    import numpy as np

    from gen2sm import geometry
    from gen2sm.eval.metrics import random_azimuth_errors

    truth = geometry.relative_rotation(0.0, 0.0, 100.0)  # both cameras on the equator, the query 100° round
    err = random_azimuth_errors(0.0, 0.0, truth, n_azimuths=360)
    gap = np.abs((np.arange(360.0) - 100.0 + 180.0) % 360.0 - 180.0)
    assert err.shape == (360,) and err.dtype == torch.float64
    np.testing.assert_allclose(err.numpy(), gap, atol=1e-5)
    # the guess is read as the estimator reads it: a look-at warp of the query moves every error alike
    rect = geometry.relative_rotation(0.0, 4.0, 3.0)
    tilted = random_azimuth_errors(0.0, 0.0, geometry.relative_rotation(0.0, 0.0, 100.0, None, rect), 360, None, rect)
    np.testing.assert_allclose(tilted.numpy(), gap, atol=1e-5)
