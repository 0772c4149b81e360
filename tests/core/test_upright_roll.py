"""Roll-aware cameras: the upright reading of a looked-at viewpoint, in-plane roll of views, views from below."""

import math

import cv2

import numpy as np
import pytest
import torch

from gen2sm import geometry
from gen2sm.images import View, load_view


def _warped(theta0, phi0, bbox, K):
    """A no-roll original camera, its look-at rotation for ``bbox`` and the warped viewpoint."""
    R0 = geometry.viewpoint_to_rotation(theta0, phi0)
    rect = geometry.look_at_rotation(bbox, K)
    el, az = geometry.rotation_to_viewpoint(rect @ R0)
    return R0, rect, float(el), float(az)


K = np.array([[150.0, 0, 64], [0, 150.0, 64], [0, 0, 1]])


@pytest.mark.parametrize("theta0,phi0,bbox", [(30.0, 10.0, (80, 20, 120, 60)), (-25.0, 200.0, (0, 70, 40, 127)),
                                             (60.0, 300.0, (90, 90, 127, 127)), (5.0, 0.0, (10, 40, 50, 80))])
def test_image_upright_recovers_the_original_camera_exactly(theta0, phi0, bbox):
    R0, rect, el, az = _warped(theta0, phi0, bbox, K)
    R = geometry.camera_rotation(el, az, rect, upright="image")
    assert float(geometry.rotation_error(R, R0)) < 1e-6
    # the official reading misses the warp's roll (it is what the oracle's old 1-5 degree floor was)
    official = geometry.camera_rotation(el, az, rect, upright="looked_at")
    assert float(geometry.rotation_error(official, R0)) > 0.05
    assert torch.allclose(official, rect.T @ geometry.viewpoint_to_rotation(el, az))


def test_both_readings_agree_without_a_warp_and_roll_is_undone():
    for up in geometry.UPRIGHT_MODELS:
        assert torch.allclose(geometry.camera_rotation(20.0, 70.0, None, upright=up), geometry.viewpoint_to_rotation(20.0, 70.0))
        assert torch.allclose(geometry.camera_rotation(20.0, 70.0, torch.eye(3, dtype=torch.float64), upright=up),
                              geometry.viewpoint_to_rotation(20.0, 70.0), atol=1e-12)
    _, rect, el, az = _warped(30.0, 10.0, (80, 20, 120, 60), K)
    R = geometry.camera_rotation(el, az, rect, roll=17.0, upright="image")
    assert torch.allclose(R, geometry.rotation_z(17.0).T @ geometry.camera_rotation(el, az, rect, upright="image"))


def test_relative_rotation_upright_image_is_exact_and_default_unchanged():
    Rr0, rect_r, el_r, az_r = _warped(25.0, 40.0, (70, 10, 110, 50), K)
    Rq0, rect_q, el_q, az_q = _warped(50.0, 140.0, (10, 80, 60, 127), K)
    R = geometry.relative_rotation(el_r, el_q, az_q - az_r, rect_r, rect_q, upright="image")
    assert float(geometry.rotation_error(R, Rq0 @ Rr0.T)) < 1e-6
    official = rect_q.T @ geometry.viewpoint_to_rotation(el_q, az_q - az_r) @ geometry.viewpoint_to_rotation(el_r, 0.0).T @ rect_r
    assert torch.allclose(geometry.relative_rotation(el_r, el_q, az_q - az_r, rect_r, rect_q), official)


def test_bad_upright():
    with pytest.raises(ValueError, match="upright must be one of"):
        geometry.camera_rotation(10.0, 0.0, upright="gravity")
    with pytest.raises(ValueError, match="roll"):
        geometry.camera_rotation(10.0, 0.0, roll=float("nan"))


def test_fibonacci_band():
    el, az = geometry.fibonacci_viewpoints(64)
    el2, az2 = geometry.fibonacci_viewpoints(64, (0.0, 90.0))
    assert torch.equal(el, el2) and torch.equal(az, az2)
    el_s, az_s = geometry.fibonacci_viewpoints(64, (-90.0, 90.0))
    assert torch.equal(az_s, az)  # the same azimuths, spread over the sphere
    assert float(el_s.min()) == pytest.approx(-90.0) and float(el_s.max()) < 90.0
    assert int((el_s < 0).sum()) == 32  # even in area: half below the equator
    el_b, _ = geometry.fibonacci_viewpoints(10, (-30.0, 30.0))
    assert float(el_b.min()) == pytest.approx(-30.0) and float(el_b.max()) < 30.0
    for bad in [(10.0, 10.0), (-100.0, 0.0), (0.0,)]:
        with pytest.raises(ValueError, match="band"):
            geometry.fibonacci_viewpoints(8, bad)


# -- rolled renders and views (need the headless renderer) -------------------------------------------
@pytest.fixture(scope="module")
def renderer():
    pytest.importorskip("pyrender")
    from gen2sm.data.synthetic import Renderer, procedural_object

    with Renderer(procedural_object(123), size=96) as r:
        yield r


def test_renderer_roll_turns_the_camera_about_its_axis(renderer):
    a, b = renderer.render(30.0, 40.0), renderer.render(30.0, 40.0, roll=90.0)
    assert np.allclose(b.pose[:3, :3], geometry.rotation_z(90.0).numpy() @ a.pose[:3, :3])
    assert np.allclose(b.pose[:3, 3], a.pose[:3, 3])
    assert b.meta["viewpoint"]["roll"] == 90.0 and "roll" not in a.meta["viewpoint"]
    # x_cam = R_z(90) x: what was to the right (+x) is now below (+y): the mask's centroid turns clockwise
    ya, xa = (np.argwhere(a.mask).mean(0) - 47.5)
    yb, xb = (np.argwhere(b.mask).mean(0) - 47.5)
    assert xb == pytest.approx(-ya, abs=1.0) and yb == pytest.approx(xa, abs=1.0)


@pytest.mark.parametrize("roll", [25.0, -40.0])
def test_load_view_roll_undoes_a_rolled_camera(renderer, roll):
    upright = load_view(renderer.render(35.0, 20.0))
    rolled = load_view(renderer.render(35.0, 20.0, roll=roll))
    back = rolled.rolled(-roll)
    assert back.roll == -roll
    assert float((back.image - upright.image).abs().mean()) < 0.25 * float((rolled.image - upright.image).abs().mean())
    lv, lu = back.meta["looked_at_viewpoint"], upright.meta["looked_at_viewpoint"]
    assert lv["elevation"] == pytest.approx(lu["elevation"], abs=0.5)
    # the original camera, read from the de-rolled view, is the rolled render's camera
    R = geometry.camera_rotation(lv["elevation"], lv["azimuth"], back.rect, back.roll, upright="image")
    truth = geometry.rotation_z(roll) @ geometry.viewpoint_to_rotation(35.0, 20.0)
    assert float(geometry.rotation_error(R, truth)) < 1e-6


def test_roll_is_kept_in_a_state_and_needs_the_original(renderer):
    v = load_view(renderer.render(20.0, 0.0), roll=10.0)
    restored = View.from_state(v.state_tensors("x."), v.state_info(), "x.")
    assert restored.roll == 10.0 and restored.original is None
    with pytest.raises(ValueError, match="keeps no original image"):
        restored.rolled(5.0)
    with pytest.raises(ValueError, match="roll"):
        load_view(renderer.render(20.0, 0.0), roll=math.inf)


def test_views_from_below(renderer):
    v = load_view(renderer.render(-50.0, 120.0))
    lv = v.meta["looked_at_viewpoint"]
    assert -60.0 < lv["elevation"] < -40.0
    R = geometry.camera_rotation(lv["elevation"], lv["azimuth"], v.rect, upright="image")
    assert float(geometry.rotation_error(R, geometry.viewpoint_to_rotation(-50.0, 120.0))) < 1e-6


def test_synthetic_pairs_roll_and_lower_hemisphere():
    from gen2sm.data.pairs import synthetic_pairs

    plain = synthetic_pairs(["procedural:1"], 4, seed=3)
    rolled = synthetic_pairs(["procedural:1"], 4, seed=3, query_roll=(-45.0, 45.0), query_elevation=(0.0, 60.0))
    assert [p.query for p in plain] == [p.query for p in rolled]  # the roll is drawn apart
    assert all(-45.0 <= p.query_roll <= 45.0 for p in rolled) and len({p.query_roll for p in rolled}) == 4
    p = rolled[0]
    truth = geometry.rotation_z(p.query_roll) @ geometry.viewpoint_to_rotation(*p.query[:2]) @ geometry.viewpoint_to_rotation(*p.reference[:2]).T
    assert torch.allclose(p.gt_rotation(), truth)
    below = synthetic_pairs(["procedural:1"], 3, seed=0, query_elevation=(-45.0, -10.0))
    assert all(-45.0 <= q.query[0] <= -10.0 for q in below)
    with pytest.raises(ValueError, match="query_roll"):
        synthetic_pairs(["procedural:1"], 2, query_roll=(10.0, -10.0))


# -- the turned mask that frames a rolled view (gen2sm.images._roll_camera) -----------------------------
def _convex_mask(vertices: np.ndarray, h: int, w: int) -> np.ndarray:
    """The pixels whose centres lie inside a convex polygon (vertices clockwise on the screen, y down)."""
    ys, xs = np.mgrid[0:h, 0:w].astype(float)
    inside = np.ones((h, w), bool)
    for (x0, y0), (x1, y1) in zip(vertices, np.roll(vertices, -1, axis=0)):
        inside &= (x1 - x0) * (ys - y0) - (y1 - y0) * (xs - x0) >= 0
    return inside


def _bbox(mask: np.ndarray) -> np.ndarray:
    ys, xs = np.nonzero(mask)
    return np.array([xs.min(), ys.min(), xs.max(), ys.max()])


def _mapped(H: np.ndarray, points: np.ndarray) -> np.ndarray:
    p = np.c_[points, np.ones(len(points))] @ H.T
    return p[:, :2] / p[:, 2:]


def test_turned_mask_of_a_quarter_turn_is_the_exact_rotation():
    from gen2sm.images import _roll_camera

    m = np.zeros((128, 128), bool)
    m[30:50, 60:100] = True  # 40 x 20, off centre
    m[50:70, 60:64] = True  # a 4-px leg: thin parts survive
    H, K_new, turned = _roll_camera(m, K, 90.0)
    off = int(K_new[0, 2] - K[0, 2])
    assert off == K_new[1, 2] - K[1, 2] and turned.shape == (128 + 2 * off,) * 2
    # R_z(90) about the principal point (64, 64), a pixel centre: (x, y) -> (64 - (y - 64), 64 + (x - 64))
    expected = np.zeros_like(turned)
    ys, xs = np.nonzero(m)
    expected[64 + (xs - 64) + off, 64 - (ys - 64) + off] = True
    np.testing.assert_array_equal(turned, expected)
    np.testing.assert_allclose(_mapped(H, np.array([[80.0, 40.0]])), [[64 - (40 - 64) + off, 64 + (80 - 64) + off]])


def test_turned_mask_frames_a_turned_back_polygon_like_the_upright_one():
    """Turning a rolled polygon back gives the upright polygon's bbox on more sides than a nearest-pixel turn.

    Both masks are exact (pixel centres inside the polygon); the framing (bbox) of the turned-back mask
    should be the upright one's. A nearest-pixel turn jags the edge and the bbox takes the outermost jag.
    """
    from gen2sm.images import _roll_camera

    angles = np.radians(np.arange(6) * 60.0 + 7.0)
    radii = np.array([38.0, 30.0, 41.0, 27.0, 35.0, 33.0])
    polygon = np.stack([67.0 + radii * np.cos(angles), 62.0 + radii * np.sin(angles)], 1)
    upright = _bbox(_convex_mask(polygon, 128, 128))
    wrong = {"turned": 0, "nearest": 0}
    for rho in np.arange(-44.0, 45.0, 6.3):
        rolled = _convex_mask(_mapped(K @ geometry.rotation_z(float(rho)).numpy() @ np.linalg.inv(K), polygon), 128, 128)
        H, K_new, turned = _roll_camera(rolled, K, -float(rho))
        nearest = cv2.warpPerspective(rolled.astype(np.uint8), H, turned.shape[::-1], flags=cv2.INTER_NEAREST) > 0
        expected = upright + (K_new[0, 2] - K[0, 2])
        wrong["turned"] += int(np.abs(_bbox(turned) - expected).sum())
        wrong["nearest"] += int(np.abs(_bbox(nearest) - expected).sum())
    # 15 turns x 4 sides; measured: 9 pixels off for the turned mask, 19 for nearest pixels
    assert wrong["turned"] <= 12 and wrong["turned"] < wrong["nearest"], wrong


def test_turned_mask_keeps_a_speck_and_an_object_at_the_border():
    from gen2sm.images import _roll_camera

    speck = np.zeros((64, 64), bool)
    speck[10, 20] = True  # blurred below 0.5: the nearest-pixel turn is kept instead of nothing
    assert _roll_camera(speck, K, 30.0)[2].sum() >= 1
    edge = np.zeros((64, 64), bool)
    edge[:, :12] = True  # touches three sides of the image
    H, _, turned = _roll_camera(edge, K, 0.001)
    corners = _mapped(H, np.array([[0.0, 0.0], [11.0, 63.0]]))
    np.testing.assert_allclose(_bbox(turned)[[0, 1]], np.round(corners[0]), atol=1)
    np.testing.assert_allclose(_bbox(turned)[[2, 3]], np.round(corners[1]), atol=1)
