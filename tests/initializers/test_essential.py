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

    def identity(self):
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


def test_the_same_image_twice_takes_the_homography_and_gives_no_rotation():
    """No parallax: every match maps to itself, so no translation is determined; the homography's rotation is I."""
    P0 = geometry.viewpoint_to_pose(30.0, 0.0, 2.0).numpy()
    ini = EssentialInitializer(matcher=_ExactMatcher(P0, P0))
    R_w, info = ini.relative_rotation(_view("ref"), _view("query"))
    assert info["model"] == "homography" and np.abs(R_w - np.eye(3)).max() < 1e-6
    (p,) = ini.propose(_view("ref"), _view("query"), 30.0)
    assert p.elevation == pytest.approx(30.0, abs=1e-4) and float(geometry.azimuth_difference(p.azimuth, 0.0)) == pytest.approx(0.0, abs=1e-4)


def test_a_pure_rotation_takes_the_homography_rotation():
    """Known answer: the query camera turned in place by 12° about its y axis and 5° about x (same centre)."""
    P0 = geometry.viewpoint_to_pose(30.0, 0.0, 2.0).numpy()
    turn = (geometry.rotation_x(5.0) @ geometry.rotation_y(12.0)).double().numpy()
    P1 = P0.copy()
    P1[:3, :3] = turn @ P0[:3, :3]
    P1[:3, 3] = turn @ P0[:3, 3]  # the same camera centre: -R^T t unchanged
    R_w, info = EssentialInitializer(matcher=_ExactMatcher(P0, P1)).relative_rotation(_view("ref"), _view("query"))
    assert info["model"] == "homography"
    assert float(geometry.rotation_error(R_w, turn)) < 0.01


def test_parallax_keeps_the_essential_matrix():
    P0 = geometry.viewpoint_to_pose(30.0, 0.0, 2.0).numpy()
    P1 = geometry.viewpoint_to_pose(40.0, 35.0, 2.0).numpy()
    R_w, info = EssentialInitializer(matcher=_ExactMatcher(P0, P1)).relative_rotation(_view("ref"), _view("query"))
    assert info["model"] == "essential" and info["homography_inliers"] < info["essential_inliers"]
    with pytest.raises(ValueError, match="homography_share"):
        EssentialInitializer(homography_share=0.0)


def test_the_proposal_carries_the_rotation_and_unwarping_gives_the_original_cameras():
    """Known answer for unwarped_rotation: views whose look-at turned them by rect (and a roll) give back P1 P0^T."""
    from gen2sm.initializers import unwarped_rotation

    P0 = geometry.viewpoint_to_pose(25.0, 0.0, 2.0).numpy()
    P1 = geometry.viewpoint_to_pose(35.0, 60.0, 2.0).numpy()
    rect0 = geometry.rotation_y(4.0).double()
    rect1 = (geometry.rotation_x(-3.0) @ geometry.rotation_y(2.0)).double()
    roll1 = 20.0
    turn1 = rect1 @ geometry.rotation_z(roll1).double()
    # the warped cameras: R_warp = rect R_z(roll) R_orig
    W0, W1 = rect0.numpy() @ P0[:3, :3], turn1.numpy() @ P1[:3, :3]
    R_w = W1 @ W0.T
    ref = types.SimpleNamespace(rect=rect0, roll=0.0)
    query = types.SimpleNamespace(rect=rect1, roll=roll1)
    R = unwarped_rotation(R_w, ref, query)
    assert float(geometry.rotation_error(R, P1[:3, :3] @ P0[:3, :3].T)) < 1e-6
    (p,) = EssentialInitializer(matcher=_ExactMatcher(P0, P1)).propose(_view("ref"), _view("query"), 25.0)
    assert float(geometry.rotation_error(torch.tensor(p.rotation), P1[:3, :3] @ P0[:3, :3].T)) < 0.05


def _photo_view(name, rect, side):
    """A view that keeps its original image (side x side, the object everywhere) and a look-at turn ``rect``."""
    return types.SimpleNamespace(image=torch.zeros(3, 256, 256), image_K=torch.from_numpy(K), K=torch.from_numpy(K), name=name,
                                 rect=rect, roll=0.0, original={"image": np.zeros((side, side, 3), np.uint8),
                                                                "mask": np.ones((side, side), bool), "K": K})


@pytest.mark.parametrize("side, images, used", [(512, "original", "original"), (128, "original", "original"),
                                                (512, "prepared", "prepared")])
def test_matching_the_originals_turns_their_rotation_into_the_warped_cameras(side, images, used):
    """Known answer: exact matches of the original cameras P0, P1 give R_w = T_q (R_1 R_0^T) T_r^T when the originals are
    matched; the prepared images' matches give R_w directly."""
    P0 = geometry.viewpoint_to_pose(25.0, 0.0, 2.0).numpy()
    P1 = geometry.viewpoint_to_pose(40.0, 55.0, 2.0).numpy()
    T0, T1 = geometry.rotation_y(6.0).double(), (geometry.rotation_x(-4.0) @ geometry.rotation_y(3.0)).double()
    ini = EssentialInitializer(matcher=_ExactMatcher(P0, P1), images=images)
    R_w, info = ini.relative_rotation(_photo_view("ref", T0, side), _photo_view("query", T1, side))
    assert info["images"] == used
    R = P1[:3, :3] @ P0[:3, :3].T
    expected = T1.numpy() @ R @ T0.numpy().T if used == "original" else R  # the exact matcher's points are the originals'
    assert float(geometry.rotation_error(R_w, expected)) < 0.05
    with pytest.raises(ValueError, match="images must be"):
        EssentialInitializer(images="auto")
