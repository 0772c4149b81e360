r"""Forward splatting: an image with depth, seen from another camera.

The geometry behind a depth-reprojection pathway (GenWarp, ViewCrafter and GeNVS condition on such
renders): every source pixel is lifted to 3D with its depth, moved into the target camera and
splatted onto the target image plane.

* **Lifting** with kornia (:func:`kornia.geometry.depth.depth_to_3d_v2`): pixel ``(u, v)`` with depth
  ``z`` is the point ``z K⁻¹ [u, v, 1]`` in the source camera's OpenCV frame (x right, y down, z
  forward; pixel centres at integer coordinates, as :class:`gen2sm.data.synthetic.Render`'s ``K``).
* **Moving**: ``X_t = R X_s + t`` — ``(R, t)`` maps source-camera to target-camera coordinates
  (for world-to-camera poses ``(R_s, t_s)``, ``(R_t, t_t)``: ``R = R_t R_sᵀ``, ``t = t_t - R t_s``).
* **Splatting** (softmax splatting, Niklaus & Liu 2020): each point spreads bilinearly onto the four
  target pixels around its projection, weighted by ``exp(-(z_t - z_near) / temperature)`` with
  ``z_near`` the nearest depth landing on that pixel, so that nearer surfaces win where several land
  (a soft z-buffer), and the splatted sum is normalised.
  Everything is differentiable in ``R``, ``t`` and the depth (through the projected positions and the
  depth weights), so a pose refinement can run through it.

Outputs: the warped image, the **visibility** (the bilinear coverage of each target pixel, clamped to
[0, 1]: 0 where nothing lands — disocclusions and the background) and the **source coordinates**
(normalised to [-1, 1], ``grid_sample`` convention) of what landed there.
"""

from __future__ import annotations

import torch

__all__ = ["forward_splat", "relative_pose"]


def relative_pose(pose_source: torch.Tensor, pose_target: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """``(R, t)`` from source-camera to target-camera coordinates of two world-to-camera poses ``(B, 4, 4)``."""
    Rs, ts = pose_source[..., :3, :3], pose_source[..., :3, 3]
    Rt, tt = pose_target[..., :3, :3], pose_target[..., :3, 3]
    R = Rt @ Rs.transpose(-1, -2)
    return R, tt - torch.einsum("...ij,...j->...i", R, ts)


def forward_splat(
    source: torch.Tensor,
    depth: torch.Tensor,
    K: torch.Tensor,
    R: torch.Tensor,
    t: torch.Tensor,
    temperature: float = 0.01,
    background: float = 0.0,
    eps: float = 1e-6,
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Splat ``source`` with its ``depth`` into the target camera (module docstring).

    Args:
        source: ``(B, C, H, W)`` image (any values).
        depth: ``(B, 1, H, W)`` or ``(B, H, W)`` camera-frame depth of each source pixel; pixels with
            depth ``<= 0`` (background) are not splatted.
        K: ``(3, 3)`` or ``(B, 3, 3)`` pixel intrinsics, shared by both cameras.
        R: ``(B, 3, 3)`` rotation source camera → target camera.
        t: ``(B, 3)`` translation source camera → target camera (object units).
        temperature: depth scale (object units) of the soft z-buffer; smaller is harder.
        background: value of target pixels nothing lands on.
        eps: floor of the normalising sums and of the target depth.

    Returns:
        ``(warped (B, C, H, W), visibility (B, 1, H, W), source_coords (B, 2, H, W))``, float32.

    Raises:
        ValueError: shapes that do not fit together, or a non-positive temperature.

    Example:
        >>> img, d = torch.rand(1, 3, 4, 4), torch.ones(1, 1, 4, 4)
        >>> K = torch.tensor([[4.0, 0, 1.5], [0, 4.0, 1.5], [0, 0, 1]])
        >>> w, vis, _ = forward_splat(img, d, K, torch.eye(3)[None], torch.zeros(1, 3))
        >>> bool(torch.allclose(w, img, atol=1e-4)), bool((vis > 0.99).all())  # identity pose
        (True, True)
    """
    from kornia.geometry.depth import depth_to_3d_v2

    depth = _check_splat_inputs(source, depth, R, t, temperature)
    B, C, H, W = source.shape
    with torch.autocast(source.device.type, enabled=False):
        src, z = source.float(), depth.float()
        Kb = (K if K.ndim == 3 else K.expand(B, 3, 3)).float().to(src.device)
        points = depth_to_3d_v2(z, Kb)  # (B, H, W, 3), source-camera frame
        u, v, zt, valid = _project_moved(points, z, Kb, R, t, eps)
        values = torch.cat([src, _source_grid(B, H, W, src.device)], 1).flatten(2)  # (B, C + 2, HW)
        corners = _bilinear_corners(u, v, valid, H, W)
        znear = _nearest_depth(corners, zt, B, H * W, src.device)
        num, den, cover = _soft_splat(values, corners, zt, znear, temperature)
        filled = den > eps
        out = torch.where(filled, num / den.clamp(min=eps), torch.zeros_like(num))
        warped = torch.where(filled, out[:, :C], torch.full_like(out[:, :C], background)).view(B, C, H, W)
        source_coords = out[:, C:].view(B, 2, H, W)
        visibility = cover.clamp(max=1.0).view(B, 1, H, W)
    return warped, visibility, source_coords


def _check_splat_inputs(source: torch.Tensor, depth: torch.Tensor, R: torch.Tensor, t: torch.Tensor,
                        temperature: float) -> torch.Tensor:
    """:func:`forward_splat`'s inputs checked; returns the depth as ``(B, H, W)``.

    Raises:
        ValueError: shapes that do not fit together, or a non-positive temperature.
    """
    if source.ndim != 4:
        raise ValueError(f"source must have shape (B, C, H, W), got {tuple(source.shape)}")
    B, C, H, W = source.shape
    depth = depth[:, 0] if depth.ndim == 4 else depth
    if depth.shape != (B, H, W):
        raise ValueError(f"depth must have shape (B, 1, H, W) or (B, H, W) matching the source {(B, H, W)}, got {tuple(depth.shape)}")
    if R.shape != (B, 3, 3) or t.shape != (B, 3):
        raise ValueError(f"R must be (B, 3, 3) and t (B, 3) with B = {B}, got {tuple(R.shape)} and {tuple(t.shape)}")
    if not temperature > 0:
        raise ValueError(f"temperature must be positive, got {temperature}")
    return depth


def _project_moved(points: torch.Tensor, z: torch.Tensor, K: torch.Tensor, R: torch.Tensor, t: torch.Tensor,
                   eps: float) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
    """Source-camera points ``(B, H, W, 3)`` moved into the target camera and projected.

    Returns:
        ``(u, v, z_target, valid)``, each ``(B, H, W)``: the target pixel coordinates, the target-camera
        depth, and whether the point is splatted (source depth > 0 and in front of the target camera).
    """
    moved = torch.einsum("bij,bhwj->bhwi", R.float(), points) + t.float()[:, None, None, :]
    zt = moved[..., 2]
    valid = (z > 0) & (zt > eps)
    zs = zt.clamp(min=eps)
    fx, fy, cx, cy = (K[:, 0, 0], K[:, 1, 1], K[:, 0, 2], K[:, 1, 2])
    u = fx[:, None, None] * moved[..., 0] / zs + cx[:, None, None]
    v = fy[:, None, None] * moved[..., 1] / zs + cy[:, None, None]
    return u, v, zt, valid


def _source_grid(B: int, H: int, W: int, device: torch.device) -> torch.Tensor:
    """``(B, 2, H, W)`` float32 coordinates of every source pixel, normalised to [-1, 1] (``grid_sample``'s x, y)."""
    ys, xs = torch.meshgrid(torch.arange(H, device=device, dtype=torch.float32),
                            torch.arange(W, device=device, dtype=torch.float32), indexing="ij")
    return torch.stack([2.0 * xs / max(W - 1, 1) - 1.0, 2.0 * ys / max(H - 1, 1) - 1.0])[None].expand(B, 2, H, W)


def _bilinear_corners(u: torch.Tensor, v: torch.Tensor, valid: torch.Tensor, H: int,
                      W: int) -> list[tuple[torch.Tensor, torch.Tensor, torch.Tensor]]:
    """The four target pixels around each projection ``(u, v)`` ``(B, H, W)``, and how much each point covers them.

    Returns:
        Four ``(index, weight, strong)``, each ``(B, HW)``: the flat target pixel, the bilinear weight
        (0 for an invalid point or a pixel outside the image) and whether the point covers that pixel by
        more than a tenth.
    """
    u0, v0 = torch.floor(u).detach(), torch.floor(v).detach()
    corners = []
    for du in (0.0, 1.0):
        for dv in (0.0, 1.0):
            ui, vi = u0 + du, v0 + dv
            bil = (1.0 - (u - ui).abs()).clamp(min=0.0) * (1.0 - (v - vi).abs()).clamp(min=0.0)
            inside = valid & (ui >= 0) & (ui <= W - 1) & (vi >= 0) & (vi <= H - 1) & (bil > 0)
            idx = (vi.clamp(0, H - 1) * W + ui.clamp(0, W - 1)).long().flatten(1)  # (B, HW)
            corners.append((idx, (bil * inside).flatten(1), (inside & (bil > 0.1)).flatten(1)))
    return corners


def _nearest_depth(corners: list[tuple[torch.Tensor, torch.Tensor, torch.Tensor]], zt: torch.Tensor, B: int,
                   pixels: int, device: torch.device) -> torch.Tensor:
    """``(B, pixels)`` the nearest target depth landing on each target pixel (``inf`` where none lands).

    A z-buffer over the corners a point covers by more than a tenth, not differentiated: the soft
    weights of :func:`_soft_splat` are relative to it, so they never underflow, and a grazing
    neighbour does not blank a pixel.
    """
    far = torch.full((B, pixels), float("inf"), device=device)
    z_flat = zt.detach().flatten(1)
    znear = far
    for idx, _, strong in corners:
        znear = znear.scatter_reduce(1, idx, torch.where(strong, z_flat, far), reduce="amin")
    return znear


def _soft_splat(values: torch.Tensor, corners: list[tuple[torch.Tensor, torch.Tensor, torch.Tensor]], zt: torch.Tensor,
                znear: torch.Tensor, temperature: float) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Softmax splatting of ``values`` ``(B, V, HW)`` onto the corners, weighted ``bil · exp(-(z - z_near) / temperature)``.

    Returns:
        ``(num (B, V, HW), den (B, 1, HW), cover (B, 1, HW))``: the weighted sums of the values, of the
        weights, and of the bilinear weights alone.
    """
    B, V, P = values.shape
    z_flat = zt.detach().flatten(1)
    num = torch.zeros(B, V, P, device=values.device)
    den = torch.zeros(B, 1, P, device=values.device)
    cover = torch.zeros(B, 1, P, device=values.device)
    for idx, bil, _ in corners:
        near = znear.gather(1, idx)
        gap = (zt.flatten(1) - torch.where(torch.isfinite(near), near, z_flat)).clamp(min=0.0)
        w = bil * torch.exp(-gap / temperature)
        num = num.scatter_add(2, idx[:, None].expand(B, V, -1), values * w[:, None])
        den = den.scatter_add(2, idx[:, None], w[:, None])
        cover = cover.scatter_add(2, idx[:, None], bil[:, None])
    return num, den, cover
