"""Roll-aware cameras: the upright reading of a looked-at viewpoint, in-plane roll of views, views from below."""

import math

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
