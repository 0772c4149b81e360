"""The essential-matrix initializer: known-answer viewpoints from exact matches, refusals, settings."""

import types

import numpy as np
import pytest
import torch

from gen2sm import geometry
from gen2sm.initializers import EssentialInitializer, InitializerRefused, Proposal
from gen2sm.matching import Matcher, Matches

K = np.array([[280.0, 0.0, 128.0], [0.0, 280.0, 128.0], [0.0, 0.0, 1.0]])


class _ExactMatcher(Matcher):
    """Matches of 3-D points projected by two known cameras (the images are ignored)."""

    name = "exact"

    def __init__(self, P0, P1, n=80, seed=0):
        X = np.random.default_rng(seed).uniform(-0.4, 0.4, (n, 3))
        self.points = [self._project(P, X) for P in (P0, P1)]

    @staticmethod
    def _project(P, X):
        x = (K @ (P[:3, :3] @ X.T + P[:3, 3:4])).T
        return x[:, :2] / x[:, 2:]

    def match(self, image0, image1):
        return Matches(self.points[0], self.points[1], np.ones(len(self.points[0])))

    def match_foreground(self, image0, image1, threshold=245):
        return self.match(image0, image1)

    def config(self):
        return {"name": self.name}


def _view(name):
    return types.SimpleNamespace(image=torch.zeros(3, 256, 256), image_K=torch.from_numpy(K), K=torch.from_numpy(K), name=name)


@pytest.mark.parametrize("ref_el, q_el, q_az", [(30.0, 45.0, 50.0), (10.0, 25.0, 320.0), (40.0, 20.0, 15.0)])
def test_exact_matches_give_the_true_viewpoint(ref_el, q_el, q_az):
    """Known answer: cameras 2 units from the object at (θ_r, 0) and (θ_q, φ_q), no roll, looking at
    the origin (gen2sm's convention, geometry.viewpoint_to_pose)."""
    P0 = geometry.viewpoint_to_pose(ref_el, 0.0, 2.0).numpy()
    P1 = geometry.viewpoint_to_pose(q_el, q_az, 2.0).numpy()
    ini = EssentialInitializer(matcher=_ExactMatcher(P0, P1))
    (p,) = ini.propose(_view("ref"), _view("query"), ref_el)
    assert isinstance(p, Proposal)
    assert p.elevation == pytest.approx(q_el, abs=0.05) and float(geometry.azimuth_difference(p.azimuth, q_az)) == pytest.approx(0.0, abs=0.05)
    assert p.roll == pytest.approx(0.0, abs=0.05) and p.confidence > 0.95 and p.info["inliers"] >= 76
    R_w, _ = ini.relative_rotation(_view("ref"), _view("query"))
    truth = P1[:3, :3] @ P0[:3, :3].T
    assert float(geometry.rotation_error(R_w, truth)) < 0.05


def test_too_few_matches_or_inliers_are_refused_with_the_reason():
    P0 = geometry.viewpoint_to_pose(30.0, 0.0, 2.0).numpy()
    P1 = geometry.viewpoint_to_pose(35.0, 20.0, 2.0).numpy()
    few = EssentialInitializer(matcher=_ExactMatcher(P0, P1, n=6))
    with pytest.raises(InitializerRefused, match="6 foreground matches .* fewer than 12"):
        few.propose(_view("ref"), _view("query"), 30.0)
    noisy = _ExactMatcher(P0, P1, n=40)
    noisy.points[1] = np.random.default_rng(1).uniform(0, 256, noisy.points[1].shape)  # matches that agree with no motion
    with pytest.raises(InitializerRefused, match="inliers|no essential matrix"):
        EssentialInitializer(matcher=noisy, min_inliers=30).propose(_view("ref"), _view("query"), 30.0)
    with pytest.raises(ValueError, match="needs 5"):
        EssentialInitializer(min_inliers=3)
