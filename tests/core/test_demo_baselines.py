"""The demo's trivial baselines: "no change" and a random azimuth, as known answers."""

import pytest
import torch

from gen2sm import geometry
from gen2sm.demo import trivial_baselines


def test_at_the_equator_the_baselines_are_the_azimuth_gap():
    truth = geometry.relative_rotation(0.0, 0.0, 100.0)  # the query is 100 degrees round at the same elevation
    b = trivial_baselines(0.0, 0.0, torch.eye(3, dtype=torch.float64), torch.eye(3, dtype=torch.float64), truth)
    assert b["no_change"] == pytest.approx(100.0, abs=1e-6)
    assert b["random_azimuth"]["median"] == pytest.approx(90.0, abs=0.5)
    assert b["random_azimuth"]["acc30"] == pytest.approx(60.0 / 360.0, abs=0.005)
    assert b["random_azimuth"]["acc15"] == pytest.approx(30.0 / 360.0, abs=0.005)


def test_no_change_is_exact_when_the_query_did_not_move():
    rect = geometry.relative_rotation(0.0, 5.0, 3.0)  # any rotation as a look-at warp
    truth = geometry.relative_rotation(20.0, 20.0, 0.0, rect, rect)
    assert trivial_baselines(20.0, 20.0, rect, rect, truth)["no_change"] == pytest.approx(0.0, abs=1e-5)


def test_the_figure_states_the_error_the_verdict_and_both_baselines():
    from gen2sm.demo import DEMO_THRESHOLD, ROW_TITLES, figure_summary

    baselines = {"no_change": 86.4, "random_azimuth": {"median": 89.9, "acc15": 0.08, "acc30": 0.1667}}
    missed, base = figure_summary(37.9, baselines)
    assert missed == "rotation error 37.9°: missed the 30° mark" and DEMO_THRESHOLD == 30.0
    assert "'no change' (the reference's own viewpoint) 86.4°" in base and "median 89.9°, within 30° 17% of the time" in base
    assert figure_summary(12.25, baselines)[0] == "rotation error 12.2°: within 30°"
    assert figure_summary(29.99, baselines, threshold=15.0)[0].endswith("missed the 15° mark")
    assert len(ROW_TITLES) == 2 and "from the reference" in ROW_TITLES[0] and "estimated pose" in ROW_TITLES[1]
