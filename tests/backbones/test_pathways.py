"""Known answers of the ray-map and camera-FiLM pathways (gen2sm.backbones.pathways)."""

import math

import pytest
import torch

from gen2sm.backbones.pathways import RAY_FOV, RAY_RADIUS, SPHERE_RADIUS, check_pathways, input_channels, pathway_input, plucker_rays, sphere_warp
from gen2sm.backbones.zero123 import camera_embedding


def _rad(*deg):
    return torch.deg2rad(torch.tensor(deg, dtype=torch.float32))


def test_identity_delta_gives_the_condition_cameras_own_rays():
    r = plucker_rays(torch.zeros(1), torch.zeros(1), torch.zeros(1), 8)
    assert r.shape == (1, 6, 8, 8) and r.dtype == torch.float32
    f = 4.0 / math.tan(math.radians(RAY_FOV) / 2)
    c = torch.arange(8) + 0.5 - 4.0
    v, u = torch.meshgrid(c, c, indexing="ij")
    d = torch.stack([u / f, v / f, torch.ones_like(u)])
    d = d / d.norm(dim=0, keepdim=True)
    torch.testing.assert_close(r[0, :3], d, atol=1e-6, rtol=0)
    assert float(r[0, 3:].abs().max()) < 1e-6  # origin at the condition camera: zero moment


def test_opposite_camera_sits_behind_the_object_and_looks_back():
    r = plucker_rays(_rad(0.0), _rad(180.0), torch.zeros(1), 2)
    # central direction of the target camera (mean of the 4 symmetric pixel rays) points at -z
    d = r[0, :3].mean(dim=(1, 2))
    d = d / d.norm()
    torch.testing.assert_close(d, torch.tensor([0.0, 0.0, -1.0]), atol=1e-5, rtol=0)
    # moment o x d with o = (0, 0, 2R): for the ray through pixel (0, 0) (up-left in the target image)
    o = torch.tensor([0.0, 0.0, 2 * RAY_RADIUS])
    torch.testing.assert_close(r[0, 3:, 0, 0], torch.linalg.cross(o, r[0, :3, 0, 0]), atol=1e-5, rtol=0)


def test_camera_above_looks_down_along_plus_y():
    r = plucker_rays(_rad(90.0), _rad(0.0), torch.zeros(1), 2)
    d = r[0, :3].mean(dim=(1, 2))
    d = d / d.norm()
    torch.testing.assert_close(d, torch.tensor([0.0, 1.0, 0.0]), atol=1e-5, rtol=0)  # OpenCV y is down


def test_radius_delta_moves_the_camera_back():
    near = plucker_rays(torch.zeros(1), torch.zeros(1), torch.tensor([0.0]), 4)
    far = plucker_rays(torch.zeros(1), torch.zeros(1), torch.tensor([0.5]), 4)
    torch.testing.assert_close(near[:, :3], far[:, :3])  # same directions
    # o = (0, 0, -0.5): moment = o x d = (0.5 d_y, -0.5 d_x, 0)
    d = far[0, :3]
    torch.testing.assert_close(far[0, 3], 0.5 * d[1], atol=1e-6, rtol=0)
    torch.testing.assert_close(far[0, 4], -0.5 * d[0], atol=1e-6, rtol=0)


def test_rays_are_differentiable_and_float32_under_autocast():
    de = torch.tensor([0.2], requires_grad=True)
    da = torch.tensor([1.0], requires_grad=True)
    with torch.autocast("cpu", dtype=torch.bfloat16):
        r = plucker_rays(de, da, torch.zeros(1), 4)
    assert r.dtype == torch.float32
    (r[:, 3:].pow(2).sum() + r[:, :3].sum()).backward()
    assert float(de.grad.abs()) > 0 and float(da.grad.abs()) > 0


def test_pathway_input_layout_and_unconditional_rows():
    x_t, concat = torch.randn(2, 3, 4, 4), torch.randn(2, 3, 4, 4)
    de, da, dr = _rad(10.0, -20.0), _rad(30.0, 200.0), torch.zeros(2)
    emb = camera_embedding(de, da, dr)
    inp, labels = pathway_input(x_t, concat, de, da, dr, ("camera_rays", "camera_film"), unconditional=torch.tensor([True, False]))
    assert inp.shape == (2, 12, 4, 4)
    torch.testing.assert_close(inp[:, :3], x_t)
    assert float(inp[0, 3:].abs().max()) == 0.0 and float(labels[0].abs().max()) == 0.0  # dropped row
    torch.testing.assert_close(inp[1, 3:6], concat[1])
    torch.testing.assert_close(inp[1, 6:], plucker_rays(_rad(-20.0), _rad(200.0), torch.zeros(1), 4)[0], atol=1e-5, rtol=0)
    torch.testing.assert_close(labels[1], emb[1])
    inp2, labels2 = pathway_input(x_t, concat, de, da, dr, ())
    assert inp2.shape == (2, 6, 4, 4) and labels2 is None


def test_unknown_pathway_is_refused():
    assert check_pathways(["camera_film", "camera_rays", "camera_film"]) == ("camera_film", "camera_rays")
    with pytest.raises(ValueError, match="unknown camera pathway"):
        check_pathways(["plucker"])


def test_condition_elevation_sets_the_relative_frame():
    # cameras at elevation 60 on opposite sides look down at 60 degrees to each other
    # (forward directions (-1/2, 0, -sqrt(3)/2) and (1/2, 0, -sqrt(3)/2)); at the equator, 180
    r = plucker_rays(torch.zeros(1), _rad(180.0), torch.zeros(1), 2, cond_elevation=_rad(60.0))
    d = r[0, :3].mean(dim=(1, 2))
    d = d / d.norm()
    assert float(torch.rad2deg(torch.arccos(d[2]))) == pytest.approx(60.0, abs=1e-3)
    flat = plucker_rays(torch.zeros(1), _rad(180.0), torch.zeros(1), 2)
    assert float(torch.rad2deg(torch.arccos(flat[0, 2].mean() / flat[0, :3].mean(dim=(1, 2)).norm()))) == pytest.approx(180.0, abs=1e-2)


def test_sphere_warp_identity_disc_and_back_side():
    size = 16
    img = torch.rand(1, 3, size, size) * 2 - 1
    w, m = sphere_warp(img, torch.zeros(1), torch.zeros(1), torch.zeros(1))
    sel = m.expand_as(w) > 0
    torch.testing.assert_close(w[sel], img[sel], atol=1e-5, rtol=0)  # identity delta: the condition itself
    assert bool((w[~sel] == 1.0).all())  # white elsewhere
    # the mask is the sphere's silhouette: angular radius asin(rho / R)
    f = 0.5 * size / math.tan(math.radians(RAY_FOV) / 2)
    disc = math.pi * (f * math.tan(math.asin(SPHERE_RADIUS / RAY_RADIUS))) ** 2
    assert float(m.sum()) == pytest.approx(disc, rel=0.15)
    _, back = sphere_warp(img, torch.zeros(1), _rad(180.0), torch.zeros(1))
    assert float(back.sum()) < 0.05 * float(m.sum())  # the far side is unseen by the condition camera
    _, side = sphere_warp(img, torch.zeros(1), _rad(90.0), torch.zeros(1))
    # seen from the side, the caps visible from both cameras (73.9° half-angle each at R = 1.8) overlap partly
    assert 0.15 < float(side.sum()) / float(m.sum()) < 0.5


def test_sphere_warp_is_differentiable_and_shifts_with_azimuth():
    img = torch.linspace(-1, 1, 16).view(1, 1, 1, 16).expand(1, 3, 16, 16).contiguous()  # a horizontal ramp
    da = torch.tensor([0.2], requires_grad=True)
    w, m = sphere_warp(img, torch.zeros(1), da, torch.zeros(1))
    (w * m).sum().backward()
    assert float(da.grad.abs()) > 0
    w0, m0 = sphere_warp(img, torch.zeros(1), torch.zeros(1), torch.zeros(1))
    centre = (slice(None), 0, 8, 8)
    # the camera moved right (+azimuth): the centre pixel now sees a point right of the old centre
    assert float(w[centre].detach()) > float(w0[centre])
    assert input_channels(3, ("camera_rays", "camera_warp")) == 16 and input_channels(3, ()) == 6
