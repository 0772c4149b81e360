"""Known answers of the depth-splat pathway (gen2sm.backbones.pathways camera_splat) and its model plumbing."""

import json
import math

import pytest
import torch

from gen2sm import geometry
from gen2sm.backbones.depth import DepthNet
from gen2sm.backbones.pathways import (
    RAY_FOV, RAY_RADIUS, SPLAT_CHANNELS, _target_rays, depth_splat, foreground_mask, input_channels, nominal_intrinsics,
    nominal_relative_pose, pathway_input,
)
from tests._tiny import SMALL

SPLAT = ("camera_rays", "camera_splat", "camera_film")


def _rad(*deg):
    return torch.deg2rad(torch.tensor(deg, dtype=torch.float32))


def test_nominal_intrinsics_match_the_ray_maps_camera():
    K = nominal_intrinsics(32)
    assert K.dtype == torch.float32 and K.shape == (3, 3)
    assert float(K[0, 0]) == pytest.approx(16.0 / math.tan(math.radians(RAY_FOV) / 2))
    assert float(K[0, 2]) == 15.5 and float(K[1, 2]) == 15.5 and float(K[2, 2]) == 1.0


@pytest.mark.parametrize("de, da, ec", [(0.0, 90.0, 0.0), (20.0, -45.0, 10.0), (-10.0, 180.0, 30.0), (35.0, 10.0, 5.0)])
def test_relative_pose_places_the_target_camera_where_the_ray_maps_do(de, da, ec):
    R, t = nominal_relative_pose(_rad(de), _rad(da), torch.tensor([0.1]), _rad(ec))
    torch.testing.assert_close(R @ R.transpose(-1, -2), torch.eye(3)[None], atol=1e-5, rtol=0)
    assert float(torch.linalg.det(R)) == pytest.approx(1.0, abs=1e-5)
    centre = -(R.transpose(-1, -2) @ t[..., None])[..., 0]  # target camera centre in condition coordinates
    origin, d = _target_rays(_rad(de), _rad(da), torch.tensor([0.1]), _rad(ec), 2, RAY_FOV)
    torch.testing.assert_close(centre, origin, atol=1e-5, rtol=0)
    # the target's optical axis (mean of the 4 symmetric pixel rays) is R^T e_z in condition coordinates
    axis = d[0].mean(0)
    torch.testing.assert_close(axis / axis.norm(), R[0].T @ torch.tensor([0.0, 0.0, 1.0]), atol=1e-5, rtol=0)


def test_the_world_origin_stays_at_the_principal_point():
    # the cameras look at the origin, which sits on the condition's axis at the nominal distance
    R, t = nominal_relative_pose(_rad(25.0, -5.0), _rad(70.0, 200.0), torch.zeros(2), _rad(15.0, 40.0))
    X_t = R @ torch.tensor([0.0, 0.0, RAY_RADIUS]) + t
    torch.testing.assert_close(X_t, torch.tensor([[0.0, 0.0, RAY_RADIUS]] * 2), atol=1e-5, rtol=0)


def _dot(size=16, at=(7, 7), depth=RAY_RADIUS):
    img = torch.ones(1, 3, size, size)
    img[0, :, at[0], at[1]] = -1.0
    return img, torch.full((1, 1, size, size), float(depth))


def test_identity_delta_reproduces_the_condition_and_marks_the_background_unseen():
    img = torch.ones(1, 3, 16, 16)
    img[0, :, 4:12, 5:11] = torch.linspace(-1, 0.5, 3)[:, None, None]
    maps = depth_splat(img, torch.full((1, 1, 16, 16), 1.7), *(torch.zeros(1),) * 3)
    assert maps.shape == (1, SPLAT_CHANNELS, 16, 16) and maps.dtype == torch.float32
    fg = foreground_mask(img)[0, 0]
    torch.testing.assert_close(maps[0, :3][:, fg], img[0][:, fg], atol=1e-4, rtol=0)
    assert bool((maps[0, 3][fg] > 0.99).all()) and float(maps[0, 3][~fg].max()) < 1e-6
    assert bool((maps[0, :3][:, ~fg] == 1.0).all())  # nothing lands on the background: white
    # source coordinates of a landed pixel are its own (grid_sample convention)
    assert float(maps[0, 4, 4, 5]) == pytest.approx(2 * 5 / 15 - 1, abs=1e-4)
    assert float(maps[0, 5, 4, 5]) == pytest.approx(2 * 4 / 15 - 1, abs=1e-4)


def test_a_point_at_the_object_centre_lands_at_the_image_centre_from_any_view():
    img, depth = _dot(size=16, at=(8, 8))
    K = nominal_intrinsics(16)
    # pixel 8 has its centre half a pixel right/down of the principal point 7.5: the ray there, at depth
    # 1.8, is almost the world origin, so from any view it lands within a pixel of the centre
    for de, da in [(0.0, 90.0), (30.0, 180.0), (-20.0, 270.0)]:
        maps = depth_splat(img, depth, _rad(de), _rad(da), torch.zeros(1), cond_elevation=_rad(20.0))
        dark = (maps[0, :3].mean(0) < 0.5).nonzero().float()
        assert dark.numel() > 0
        assert float((dark.mean(0) - K[0, 2]).abs().max()) <= 1.0


def test_a_nearer_point_moves_the_way_the_camera_orbit_says():
    # a dot right of centre at the nominal distance: after the target orbits by +azimuth, project it with
    # geometry's own cameras (world frame) and compare where the splat puts it
    size, col = 32, 22
    img, depth = _dot(size=size, at=(15, col), depth=RAY_RADIUS - 0.2)
    K = nominal_intrinsics(size)
    el_c, d_az = 10.0, 30.0
    u = torch.tensor([col, 15.0, 1.0])
    X_c = (torch.linalg.inv(K) @ u) * (RAY_RADIUS - 0.2)
    R_c = geometry.viewpoint_to_rotation(torch.tensor([el_c]), torch.tensor([0.0])).float()[0]
    C_c = geometry.camera_center(torch.tensor([el_c]), torch.tensor([0.0]), torch.tensor([RAY_RADIUS])).float()[0]
    X_w = R_c.T @ X_c + C_c
    R_t = geometry.viewpoint_to_rotation(torch.tensor([el_c]), torch.tensor([d_az])).float()[0]
    C_t = geometry.camera_center(torch.tensor([el_c]), torch.tensor([d_az]), torch.tensor([RAY_RADIUS])).float()[0]
    X_t = R_t @ (X_w - C_t)
    expect = (K @ (X_t / X_t[2]))[:2]
    maps = depth_splat(img, depth, _rad(0.0), _rad(d_az), torch.zeros(1), cond_elevation=_rad(el_c))
    w = (1.0 - maps[0, :3].mean(0)).clamp(min=0)  # the dot's splatted mass
    ys, xs = torch.meshgrid(torch.arange(size).float(), torch.arange(size).float(), indexing="ij")
    got = torch.stack([(w * xs).sum() / w.sum(), (w * ys).sum() / w.sum()])
    torch.testing.assert_close(got, expect, atol=0.5, rtol=0)
    assert abs(float(expect[0]) - col) > 2.0  # the test does see a motion


def test_splat_is_differentiable_in_the_delta_and_the_depth():
    img = torch.ones(1, 3, 16, 16)
    img[0, :, 4:12, 4:12] = torch.rand(3, 8, 8) * 1.5 - 1.0
    da = _rad(20.0).requires_grad_(True)
    depth = torch.full((1, 1, 16, 16), 1.7, requires_grad=True)
    maps = depth_splat(img, depth, torch.zeros(1), da, torch.zeros(1))
    (maps[:, :3] * torch.linspace(0, 1, 16)).sum().backward()
    assert da.grad is not None and float(da.grad.abs()) > 0
    assert depth.grad is not None and float(depth.grad.abs().sum()) > 0


def test_depth_shape_is_checked():
    with pytest.raises(ValueError, match="depth must have shape"):
        depth_splat(torch.zeros(2, 3, 8, 8), torch.ones(2, 8, 8), *(torch.zeros(2),) * 3)


def test_pathway_input_layout_needs_depth_and_zeros_unconditional_rows():
    x_t, concat = torch.randn(2, 3, 16, 16), torch.ones(2, 3, 16, 16)
    concat[:, :, 5:10, 5:10] = -0.5
    deltas = (torch.zeros(2), _rad(0.0, 40.0), torch.zeros(2))
    with pytest.raises(ValueError, match="needs the condition's depth"):
        pathway_input(x_t, concat, *deltas, SPLAT, cond_elevation=torch.zeros(2))
    depth = torch.full((2, 1, 16, 16), 1.8)
    inp, labels = pathway_input(x_t, concat, *deltas, SPLAT, unconditional=torch.tensor([False, True]),
                                cond_elevation=torch.zeros(2), depth=depth)
    assert inp.shape == (2, input_channels(3, SPLAT), 16, 16) == (2, 18, 16, 16) and labels.shape == (2, 4)
    torch.testing.assert_close(inp[0, 12:], depth_splat(concat, depth, *deltas, cond_elevation=torch.zeros(2))[0])
    assert float(inp[1, 3:].abs().max()) == 0.0  # the unconditional row sees no condition, rays or splat


def test_foreground_is_what_is_not_white():
    img = torch.ones(1, 3, 4, 4)
    img[0, 1, 0, 0] = 1.0 - 2 * 0.02  # barely off-white: background
    img[0, 2, 1, 1] = 1.0 - 2 * 0.05  # one channel darker: object
    fg = foreground_mask(img)[0, 0]
    assert not bool(fg[0, 0]) and bool(fg[1, 1]) and int(fg.sum()) == 1


# -- the model ----------------------------------------------------------------------------------------------
def _splat_unet(seed=0):
    from gen2sm.backbones.shipped import build_shipped_unet

    return build_shipped_unet(seed, pathways=SPLAT, **SMALL)


def test_pixel_backbone_needs_and_uses_its_depth_network(tmp_path):
    from gen2sm.backbones.pixel import PixelBackbone
    from gen2sm.backbones.shipped import SHIPPED_SCHEDULER_CONFIG, load_shipped, save_shipped

    unet = _splat_unet()
    with pytest.raises(ValueError, match="needs its depth network"):
        PixelBackbone(unet, pathways=SPLAT, scheduler_config=SHIPPED_SCHEDULER_CONFIG)
    net = DepthNet((8, 8, 8))
    torch.nn.init.normal_(net.head.weight, std=0.1)  # a depth that varies with the image
    folder = save_shipped(tmp_path / "m", unet, {"pathways": list(SPLAT)}, depth_net=net)
    assert json.loads((folder / "gen2sm.json").read_text())["pathways"] == list(SPLAT)
    model = load_shipped(folder)
    assert model.pathways == tuple(sorted(SPLAT)) and isinstance(model.depth_net, DepthNet)
    imgs = torch.ones(2, 3, 16, 16)
    imgs[:, :, 4:12, 4:12] = torch.rand(2, 3, 8, 8) * 0.8
    cond = model.encode(imgs)
    assert cond["depth"].shape == (2, 1, 16, 16) and cond["depth"].dtype == torch.float32
    torch.testing.assert_close(cond["depth"], net(imgs.clamp(0, 1)), atol=1e-5, rtol=0)
    x = torch.randn(2, 3, 16, 16)
    t = torch.full((2,), 500)
    da = _rad(10.0, 60.0).requires_grad_(True)
    eps = model.predict_noise(x, t, cond, torch.zeros(2), da, torch.zeros(2), cond_elevation=_rad(20.0, 20.0))
    eps.pow(2).sum().backward()
    assert eps.shape == (2, 3, 16, 16) and float(da.grad.abs().sum()) > 0
    from gen2sm.backbones.base import Condition

    with pytest.raises(ValueError, match="has no depth"):
        model.predict_noise(x, t, Condition({"concat": cond["concat"]}), torch.zeros(2), da, torch.zeros(2),
                            cond_elevation=_rad(20.0, 20.0))
    import shutil

    shutil.rmtree(folder / "depth")
    with pytest.raises(ValueError, match="not a depth-network folder"):
        load_shipped(folder)


def test_warm_start_maps_the_input_blocks_by_name(tmp_path):
    from gen2sm.backbones.shipped import build_shipped_unet, save_shipped
    from gen2sm.training.module import warm_start

    src = build_shipped_unet(1, **SMALL)  # the shipped pathways: rays, warp, film (16 input channels)
    folder = save_shipped(tmp_path / "src", src)
    dst = _splat_unet(2)
    skipped = warm_start(dst, str(folder), SPLAT)
    assert skipped == []
    w, v = src.conv_in.weight, dst.conv_in.weight
    torch.testing.assert_close(v[:, :12], w[:, :12])  # x_t, condition, rays
    torch.testing.assert_close(v[:, 12:16], w[:, 12:16])  # warp image + mask -> splat image + visibility
    assert float(v[:, 16:].detach().abs().max()) == 0.0  # the source coordinates start unused
    torch.testing.assert_close(dst.conv_out.weight, src.conv_out.weight)


def test_training_loss_reaches_the_depth_network_unless_frozen(tmp_path):
    pytest.importorskip("lightning")
    from gen2sm.training.data import PairBatch
    from gen2sm.training.module import NovelViewModule

    depth_dir = DepthNet((8, 8, 8)).save(tmp_path / "depth")
    imgs = torch.ones(4, 3, 16, 16)
    imgs[:, :, 3:13, 3:13] = torch.rand(4, 3, 10, 10) * 0.8
    batch = PairBatch(condition=imgs, target=imgs.flip(0), d_elevation=torch.zeros(4), d_azimuth=_rad(0, 30, 60, 90),
                      d_radius=torch.zeros(4), cond_index=torch.arange(4), target_index=torch.arange(4),
                      cond_elevation=_rad(10, 10, 10, 10))
    with pytest.raises(ValueError, match="needs a depth network"):
        NovelViewModule(unet_overrides=SMALL, pathways=SPLAT)
    m = NovelViewModule(unet_overrides=SMALL, pathways=SPLAT, depth_net=str(depth_dir), p_uncond=0.0)
    m.loss(batch).backward()
    assert float(sum(p.grad.abs().sum() for p in m.depth_net.parameters())) > 0
    assert len(m.configure_optimizers()["optimizer"].param_groups) == 2
    frozen = NovelViewModule(unet_overrides=SMALL, pathways=SPLAT, depth_net=str(depth_dir), depth_lr=0.0)
    assert not any(p.requires_grad for p in frozen.depth_net.parameters())
    assert len(frozen.configure_optimizers()["optimizer"].param_groups) == 1
    assert isinstance(m.backbone().depth_net, DepthNet)
