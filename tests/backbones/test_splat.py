"""Forward splatting: identity, a known shift, occlusion, gradients, and agreement with real renders."""


import pytest
import torch

from gen2sm.backbones.splat import forward_splat, relative_pose

K8 = torch.tensor([[8.0, 0.0, 3.5], [0.0, 8.0, 3.5], [0.0, 0.0, 1.0]])


def _img(b=1, c=3, h=8, w=8, seed=0):
    return torch.rand(b, c, h, w, generator=torch.Generator().manual_seed(seed))


def test_the_identity_pose_returns_the_source_and_its_own_coordinates():
    img, depth = _img(2), torch.full((2, 1, 8, 8), 2.0)
    warped, vis, coords = forward_splat(img, depth, K8, torch.eye(3).expand(2, 3, 3), torch.zeros(2, 3))
    torch.testing.assert_close(warped, img, atol=1e-4, rtol=0)
    assert bool((vis > 0.999).all())
    xs = torch.linspace(-1, 1, 8)
    torch.testing.assert_close(coords[0, 0, 3], xs, atol=1e-4, rtol=0)  # x of row 3
    torch.testing.assert_close(coords[0, 1, :, 5], xs, atol=1e-4, rtol=0)  # y of column 5


def test_a_sideways_move_shifts_a_plane_by_f_dx_over_z():
    img, depth = _img(), torch.full((1, 1, 8, 8), 2.0)
    # the camera moves left by 0.5 (the scene moves right in its frame): u' = u + f * 0.5 / 2 = u + 2
    warped, vis, _ = forward_splat(img, depth, K8, torch.eye(3)[None], torch.tensor([[0.5, 0.0, 0.0]]), background=-1.0)
    torch.testing.assert_close(warped[..., 2:], img[..., :-2], atol=1e-4, rtol=0)
    assert bool((warped[..., :2] == -1.0).all()) and float(vis[..., :2].max()) == 0.0  # disoccluded: nothing landed


def test_the_nearer_surface_wins_where_two_land():
    img = torch.zeros(1, 1, 8, 8)
    img[..., :4] = 1.0  # near half, value 1
    depth = torch.full((1, 1, 8, 8), 2.0)
    depth[..., :4] = 1.0  # near: shift 2 px; far: shift 1 px
    warped, _, _ = forward_splat(img, depth, K8, torch.eye(3)[None], torch.tensor([[0.25, 0.0, 0.0]]), temperature=0.01)
    # target column 5 receives the near column 3 and the far column 4: the near one wins
    assert float(warped[0, 0, :, 5].min()) > 0.99
    assert float(warped[0, 0, :, 6].max()) < 0.01  # only far column 5 lands there


def test_the_splat_is_differentiable_in_the_pose_and_the_depth():
    img = _img(seed=1)
    depth = torch.full((1, 1, 8, 8), 2.0, requires_grad=True)
    t = torch.tensor([[0.1, -0.05, 0.02]], requires_grad=True)
    angle = torch.tensor(0.05, requires_grad=True)
    c, s = torch.cos(angle), torch.sin(angle)
    R = torch.stack([torch.stack([c, torch.zeros(()), s]), torch.tensor([0.0, 1.0, 0.0]), torch.stack([-s, torch.zeros(()), c])])[None]
    warped, vis, _ = forward_splat(img, depth, K8, R, t)
    (warped * torch.linspace(0, 1, 8)).sum().backward()
    for g in (t.grad, angle.grad, depth.grad):
        assert g is not None and bool(torch.isfinite(g).all()) and float(g.abs().sum()) > 0


def test_bad_shapes_are_named():
    with pytest.raises(ValueError, match="depth must have shape"):
        forward_splat(_img(), torch.ones(1, 1, 4, 4), K8, torch.eye(3)[None], torch.zeros(1, 3))
    with pytest.raises(ValueError, match="R must be"):
        forward_splat(_img(), torch.ones(1, 8, 8), K8, torch.eye(3), torch.zeros(1, 3))
    with pytest.raises(ValueError, match="temperature"):
        forward_splat(_img(), torch.ones(1, 8, 8), K8, torch.eye(3)[None], torch.zeros(1, 3), temperature=0.0)


def test_a_render_splatted_into_another_view_matches_that_views_render():
    pytest.importorskip("pyrender")
    from gen2sm.data.synthetic import Renderer, procedural_object

    with Renderer(procedural_object(3), size=96, lighting="flat") as r:
        a, b = r.render(25.0, 30.0), r.render(30.0, 50.0)
    assert a.depth is not None and a.depth.shape == (96, 96)
    hit = a.depth > 0
    assert bool((a.depth[~a.mask] == 0).all()) and float(hit[a.mask].mean()) > 0.95  # only silhouette pixels may miss
    assert 0.8 < float(a.depth[hit].min()) < float(a.depth[hit].max()) < 2.8
    R, t = relative_pose(torch.from_numpy(a.pose)[None], torch.from_numpy(b.pose)[None])
    img = torch.from_numpy(a.image).permute(2, 0, 1)[None].float() / 255.0
    depth = torch.from_numpy(a.depth)[None, None]
    warped, vis, _ = forward_splat(img, depth, torch.from_numpy(a.K), R, t)
    got, want = vis[0, 0] > 0.5, torch.from_numpy(b.mask)
    iou = float((got & want).sum()) / float((got | want).sum())
    assert float((got & ~want).sum()) < 0.02 * float(want.sum())  # nothing lands off the other view's silhouette
    assert iou > 0.8, iou  # and it covers it, up to disocclusions, stretched pixels and depth-less silhouette pixels
    both = got & want
    err = (warped[0].permute(1, 2, 0)[both] - torch.from_numpy(b.image)[both].float() / 255.0).abs().mean()
    assert float(err) < 0.05, float(err)  # flat shading: colours move with the surface
    # a wrong pose lands elsewhere
    R2, t2 = relative_pose(torch.from_numpy(a.pose)[None], torch.from_numpy(r_pose(30.0, 140.0))[None])
    _, vis2, _ = forward_splat(img, depth, torch.from_numpy(a.K), R2, t2)
    g2 = vis2[0, 0] > 0.5
    assert float((g2 & want).sum()) / float((g2 | want).sum()) < iou - 0.1


def r_pose(elevation, azimuth, radius=1.8):
    from gen2sm.geometry import viewpoint_to_pose

    return viewpoint_to_pose(elevation, azimuth, radius).numpy()
