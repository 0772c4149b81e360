r"""Extra camera pathways of gen2sm's own Zero123-style models: ray maps, warps and camera FiLM.

The real Zero123 sees the camera only through one cross-attention token, which acts as a learned
per-channel bias (one token: the same attention output at every pixel); a small model trained
briefly on it learns to ignore the camera. A model that declares these pathways in its folder's ``gen2sm.json`` also receives the camera as

* ``"camera_rays"``: per-pixel **Plücker ray maps** of the target camera, concatenated to the UNet
  input after the noisy target and the condition image (6 channels: unit direction ``d`` and
  moment ``o × d``), computed by :func:`plucker_rays`;
* ``"camera_warp"``: the condition image **warped to the target camera through a proxy sphere**
  (radius ``SPHERE_RADIUS`` at the object centre) plus its validity mask, concatenated to the input
  (4 channels, :func:`sphere_warp`): each target pixel's ray is intersected with the sphere and the
  hit point, if the condition camera sees it, is looked up in the condition image. The look-at crops
  frame every object alike, so a sphere is a crude but pose-exact geometry: for nearby views the
  warp is close to the target, which a small model can refine long before it could learn 3D from
  ray maps alone;
* ``"camera_splat"``: the condition image **forward-splatted into the target camera with its depth**
  (6 channels, :func:`depth_splat`): the warped image, its visibility (0 where nothing lands:
  disocclusions and background) and the warped source coordinates, as GenWarp conditions. The
  depth is the condition's, predicted by the model's depth network
  (:class:`gen2sm.backbones.depth.DepthNet`, a ``depth/`` sub-folder of the model folder) on the
  object's pixels (:func:`foreground_mask`); both cameras are the nominal ones of the ray maps
  (below), since a Zero123 delta carries no intrinsics;
* ``"camera_film"``: the 4-d Zero123 camera embedding ``T = [-Δel, sin Δaz, cos Δaz, Δr]`` as the
  UNet's class label (diffusers ``class_embed_type="projection"``), added to the time embedding and
  so scaling and shifting every ResNet block (``resnet_time_scale_shift="scale_shift"``).

All three are functions of the relative viewpoint (the delta condition → target and the condition's
elevation) that every backbone receives, so the interface stays the same; all are differentiable in
it, so the refinement's gradients flow. :func:`pathway_input` assembles them.

Ray-map convention (pinned by known-answer tests): the condition camera sits at viewpoint
``(el_c, 0°, RAY_RADIUS)`` and the target camera at ``(el_c + Δel, Δaz, RAY_RADIUS + Δr)`` in gen2sm's
viewpoint convention, with ``el_c`` the condition view's absolute elevation (the models declare the
``relative+condition_elevation`` pose signature, as Stable Zero123 does: the relative rotation of a
Zero123 delta depends on it; ``el_c = 0`` where it is unknown) (:mod:`gen2sm.geometry`); both look at the origin with no roll and have the
nominal pinhole intrinsics of an ``S × S`` image with field of view ``RAY_FOV`` (pixel centres at
``i + 1/2``). Rays are expressed in the **condition camera's OpenCV frame** (x right, y down,
z forward), so the identity delta gives the condition camera's own rays: ``d ∝ K⁻¹[u, v, 1]`` and
``o = 0``. Channels are ``(d_x, d_y, d_z, m_x, m_y, m_z)`` with ``m = o × d``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import torch

from gen2sm import geometry
from gen2sm.backbones.camera import camera_embedding
from gen2sm.pixels import SPLAT_FOREGROUND_DARKNESS

__all__ = [
    "PATHWAYS", "RAY_FOV", "RAY_RADIUS", "RAY_CHANNELS", "SPHERE_RADIUS", "WARP_CHANNELS",
    "SPLAT_CHANNELS", "plucker_rays", "sphere_warp", "nominal_intrinsics", "nominal_relative_pose", "foreground_mask",
    "depth_splat", "check_pathways", "pathway_input", "input_channels",
]

#: the pathways a model may declare
PATHWAYS = ("camera_rays", "camera_warp", "camera_splat", "camera_film")
#: nominal field of view (degrees) of the look-at crops the model sees
RAY_FOV = 35.0
#: nominal camera distance (object units) of the ray maps
RAY_RADIUS = 1.8
RAY_CHANNELS = 6
#: radius (object units) of the proxy sphere of the warp; the crops frame objects about this size
SPHERE_RADIUS = 0.5
WARP_CHANNELS = 4
SPLAT_CHANNELS = 6
#: a condition pixel is the object's where some channel is darker than white by more than this ([0, 1] units;
#: :data:`gen2sm.pixels.SPLAT_FOREGROUND_DARKNESS`, which says why it is not the loader's white rule)
FOREGROUND_THRESHOLD = SPLAT_FOREGROUND_DARKNESS


def input_channels(image_channels: int, pathways: Sequence[str]) -> int:
    """UNet input channels of a pathway model: x_t, condition, then the pathways' maps (rays, warp, splat)."""
    return (2 * image_channels + RAY_CHANNELS * ("camera_rays" in pathways) + WARP_CHANNELS * ("camera_warp" in pathways)
            + SPLAT_CHANNELS * ("camera_splat" in pathways))


def check_pathways(pathways: Sequence[str]) -> tuple[str, ...]:
    """Validate a list of pathway names; returns them as a sorted tuple."""
    unknown = sorted(set(pathways) - set(PATHWAYS))
    if unknown:
        raise ValueError(f"unknown camera pathway(s) {unknown}; known: {list(PATHWAYS)}")
    return tuple(sorted(set(pathways)))


def plucker_rays(
    d_elevation: torch.Tensor, d_azimuth: torch.Tensor, d_radius: torch.Tensor, size: int, fov: float = RAY_FOV,
    cond_elevation: torch.Tensor | None = None,
) -> torch.Tensor:
    """Plücker ray maps of the target camera in the condition camera's frame (module docstring).

    Args:
        d_elevation: target minus condition elevation, radians, ``(B,)``.
        d_azimuth: target minus condition azimuth, radians, ``(B,)``.
        d_radius: target minus condition distance, object units, ``(B,)``.
        size: side ``S`` of the map in pixels.
        fov: field of view of the nominal camera, degrees.
        cond_elevation: absolute elevation of the condition camera, radians, ``(B,)`` (default 0).

    Returns:
        ``(B, 6, S, S)`` float32: unit directions then moments; differentiable in the deltas.

    Example:
        >>> r = plucker_rays(torch.zeros(1), torch.zeros(1), torch.zeros(1), 4)
        >>> bool(r[:, 3:].abs().max() < 1e-6), round(float(r[0, 2].min()), 3)  # o = 0; d_z = cos(corner angle)
        (True, 0.948)
    """
    de, da, dr, ec = _deltas(d_elevation, d_azimuth, d_radius, cond_elevation)
    with torch.autocast(de.device.type, enabled=False):  # float32 geometry, also inside bf16 autocast
        return _plucker(de, da, dr, ec, size, fov)


def _deltas(d_elevation, d_azimuth, d_radius, cond_elevation, device=None) -> tuple[torch.Tensor, ...]:
    de, da, dr = (torch.as_tensor(x).float().reshape(-1) for x in (d_elevation, d_azimuth, d_radius))
    ec = torch.zeros_like(de) if cond_elevation is None else torch.as_tensor(cond_elevation).float().reshape(-1).to(de.device)
    out = torch.broadcast_tensors(de, da, dr, ec)
    return tuple(x.to(device) for x in out) if device is not None else tuple(out)


def _target_rays(de: torch.Tensor, da: torch.Tensor, dr: torch.Tensor, ec: torch.Tensor, size: int, fov: float) -> tuple[torch.Tensor, torch.Tensor]:
    """Target-camera centre ``(B, 3)`` and unit ray directions ``(B, S*S, 3)`` in condition-camera coordinates."""
    dev = de.device
    f = 0.5 * size / math.tan(math.radians(fov) / 2.0)
    c = torch.arange(size, device=dev, dtype=torch.float32) + 0.5 - 0.5 * size
    v, u = torch.meshgrid(c, c, indexing="ij")
    pix = torch.stack([u / f, v / f, torch.ones_like(u)], dim=-1).reshape(-1, 3)  # (P, 3) camera rays
    R, t = nominal_relative_pose(de, da, dr, ec)  # condition camera -> target camera
    origin = -torch.einsum("bji,bj->bi", R, t)  # target centre in condition-camera coordinates
    rot = R.transpose(-1, -2)  # target-camera -> condition-camera
    d = torch.einsum("bij,pj->bpi", rot, pix)
    return origin, d / d.norm(dim=-1, keepdim=True)


def _plucker(de: torch.Tensor, da: torch.Tensor, dr: torch.Tensor, ec: torch.Tensor, size: int, fov: float) -> torch.Tensor:
    origin, d = _target_rays(de, da, dr, ec, size, fov)
    m = torch.cross(origin[:, None, :].expand_as(d), d, dim=-1)
    rays = torch.cat([d, m], dim=-1)  # (B, P, 6)
    return rays.transpose(1, 2).reshape(-1, RAY_CHANNELS, size, size).contiguous()


def sphere_warp(
    condition: torch.Tensor,
    d_elevation: torch.Tensor,
    d_azimuth: torch.Tensor,
    d_radius: torch.Tensor,
    fov: float = RAY_FOV,
    radius: float = SPHERE_RADIUS,
    background: float = 1.0,
    cond_elevation: torch.Tensor | None = None,
) -> tuple[torch.Tensor, torch.Tensor]:
    """The condition image seen from the target camera through a proxy sphere (module docstring).

    Args:
        condition: ``(B, C, S, S)`` condition images (e.g. ``2 x - 1``).
        d_elevation, d_azimuth, d_radius: delta condition → target (radians, radians, units), ``(B,)``.
        fov: field of view of both nominal cameras (degrees).
        radius: proxy-sphere radius (object units) at the object centre.
        background: value where the target ray misses the sphere or hits a point the condition
            camera does not see (``1`` = white in ``2 x - 1``).
        cond_elevation: absolute elevation of the condition camera, radians, ``(B,)`` (default 0).

    Returns:
        ``(warped (B, C, S, S) float32, mask (B, 1, S, S) float32)``: mask 1 where the target pixel
        shows a sphere point visible in the condition. Differentiable in the deltas (through the
        sampling positions).

    Example:
        >>> img = torch.rand(1, 3, 8, 8)
        >>> w, m = sphere_warp(img, torch.zeros(1), torch.zeros(1), torch.zeros(1))
        >>> bool(torch.allclose(w[m.expand_as(w) > 0], img[m.expand_as(img) > 0], atol=1e-5))  # identity delta
        True
    """
    de, da, dr, ec = _deltas(d_elevation, d_azimuth, d_radius, cond_elevation, condition.device)
    size = condition.shape[-1]
    with torch.autocast(condition.device.type, enabled=False):
        origin, d = _target_rays(de, da, dr, ec, size, fov)
        centre = torch.tensor([0.0, 0.0, RAY_RADIUS], device=condition.device)
        w = origin - centre  # (B, 3)
        b = torch.einsum("bpi,bi->bp", d, w)
        disc = b * b - ((w * w).sum(-1, keepdim=True) - radius * radius)
        hit = disc > 0
        s = -b - torch.sqrt(disc.clamp(min=1e-12))
        P = origin[:, None, :] + s[..., None] * d  # front hit point, condition-camera coordinates
        normal = (P - centre) / radius
        visible = hit & ((normal * P).sum(-1) < 0) & (P[..., 2] > 1e-6)
        f = 0.5 * size / math.tan(math.radians(fov) / 2.0)
        z = P[..., 2].clamp(min=1e-6)
        u = f * P[..., 0] / z + 0.5 * size
        v = f * P[..., 1] / z + 0.5 * size
        grid = torch.stack([2.0 * u / size - 1.0, 2.0 * v / size - 1.0], dim=-1).reshape(-1, size, size, 2)
        sampled = torch.nn.functional.grid_sample(condition.float(), grid, mode="bilinear", padding_mode="border", align_corners=False)
        mask = visible.reshape(-1, 1, size, size).float()
        warped = sampled * mask + background * (1.0 - mask)
    return warped, mask


def nominal_intrinsics(size: int, fov: float = RAY_FOV, device: torch.device | str | None = None) -> torch.Tensor:
    """``(3, 3)`` float32 pinhole intrinsics of the nominal ``size × size`` camera (pixel centres at integers).

    The same camera as the ray maps (whose pixel centres sit at ``i + 1/2``): ``f = S / (2 tan(fov / 2))``,
    principal point ``(S - 1) / 2``.

    Example:
        >>> K = nominal_intrinsics(32)
        >>> round(float(K[0, 0]), 2), float(K[0, 2])
        (50.75, 15.5)
    """
    f = 0.5 * size / math.tan(math.radians(fov) / 2.0)
    c = 0.5 * (size - 1)
    return torch.tensor([[f, 0.0, c], [0.0, f, c], [0.0, 0.0, 1.0]], dtype=torch.float32, device=device)


def nominal_relative_pose(
    d_elevation: torch.Tensor, d_azimuth: torch.Tensor, d_radius: torch.Tensor, cond_elevation: torch.Tensor | None = None,
) -> tuple[torch.Tensor, torch.Tensor]:
    """``(R (B, 3, 3), t (B, 3))`` from the nominal condition camera's frame to the target camera's.

    Cameras as the ray maps' (module docstring): condition at ``(el_c, 0°, RAY_RADIUS)``, target at
    ``(el_c + Δel, Δaz, RAY_RADIUS + Δr)``, both looking at the origin with no roll (OpenCV frames);
    angles in radians. ``X_target = R X_condition + t``; differentiable in the deltas.

    Example:
        >>> R, t = nominal_relative_pose(torch.zeros(1), torch.zeros(1), torch.zeros(1))
        >>> bool(torch.allclose(R, torch.eye(3)[None], atol=1e-6)), bool(t.abs().max() < 1e-6)
        (True, True)
    """
    de, da, dr, ec = _deltas(d_elevation, d_azimuth, d_radius, cond_elevation)
    with torch.autocast(de.device.type, enabled=False):
        zeros = torch.zeros_like(de)
        el_c, el_t, az_t = torch.rad2deg(ec), torch.rad2deg(ec + de), torch.rad2deg(da)
        R_c = geometry.viewpoint_to_rotation(el_c, zeros).float()
        R_t = geometry.viewpoint_to_rotation(el_t, az_t).float()
        C_t = geometry.camera_center(el_t, az_t, RAY_RADIUS + dr).float()
        t_c = torch.stack([zeros, zeros, torch.full_like(zeros, RAY_RADIUS)], dim=-1)
        t_t = -torch.einsum("bij,bj->bi", R_t, C_t)
        R = R_t @ R_c.transpose(-1, -2)
        return R, t_t - torch.einsum("bij,bj->bi", R, t_c)


def foreground_mask(condition: torch.Tensor, threshold: float = FOREGROUND_THRESHOLD) -> torch.Tensor:
    """``(B, 1, S, S)`` bool: the object's pixels of condition images ``(B, C, S, S)`` in ``2 x - 1`` (white background).

    Example:
        >>> img = torch.ones(1, 3, 4, 4); img[..., 1:3, 1:3] = -0.5
        >>> int(foreground_mask(img).sum())
        4
    """
    darkness = (1.0 - (condition.float() + 1.0) / 2.0).amax(dim=1, keepdim=True)
    return darkness > threshold


def depth_splat(
    condition: torch.Tensor,
    depth: torch.Tensor,
    d_elevation: torch.Tensor,
    d_azimuth: torch.Tensor,
    d_radius: torch.Tensor,
    fov: float = RAY_FOV,
    cond_elevation: torch.Tensor | None = None,
    background: float = 1.0,
) -> torch.Tensor:
    """The ``camera_splat`` maps: the condition forward-splatted into the nominal target camera.

    Args:
        condition: ``(B, C, S, S)`` condition images in ``2 x - 1`` (white background).
        depth: ``(B, 1, S, S)`` condition-camera depth (object units; e.g. a
            :class:`~gen2sm.backbones.depth.DepthNet`'s); background pixels (:func:`foreground_mask`)
            are not splatted whatever their depth.
        d_elevation, d_azimuth, d_radius: delta condition → target (radians, radians, units), ``(B,)``.
        fov: field of view of both nominal cameras (degrees).
        cond_elevation: absolute elevation of the condition camera, radians, ``(B,)`` (default 0).
        background: value of the warped image where nothing lands.

    Returns:
        ``(B, C + 3, S, S)`` float32: warped image, visibility, source coordinates (``x, y`` in
        [-1, 1]) — :func:`gen2sm.backbones.splat.forward_splat` with :func:`nominal_intrinsics` and
        :func:`nominal_relative_pose`; differentiable in the deltas and the depth.

    Example:
        >>> img = torch.ones(1, 3, 8, 8); img[..., 2:6, 2:6] = -1.0
        >>> maps = depth_splat(img, torch.full((1, 1, 8, 8), 1.8), torch.zeros(1), torch.zeros(1), torch.zeros(1))
        >>> bool(torch.allclose(maps[:, :3], img, atol=1e-4)), int((maps[:, 3] > 0.99).sum())  # identity delta
        (True, 16)
    """
    from gen2sm.backbones.splat import forward_splat

    if depth.shape != (condition.shape[0], 1, *condition.shape[-2:]):
        raise ValueError(f"depth must have shape (B, 1, S, S) = {(condition.shape[0], 1, *condition.shape[-2:])}, got {tuple(depth.shape)}")
    de, da, dr, ec = _deltas(d_elevation, d_azimuth, d_radius, cond_elevation, condition.device)
    de, da, dr, ec = (torch.broadcast_to(x, (condition.shape[0],)) for x in (de, da, dr, ec))
    with torch.autocast(condition.device.type, enabled=False):
        R, t = nominal_relative_pose(de, da, dr, ec)
        z = torch.where(foreground_mask(condition), depth.float(), torch.zeros_like(depth, dtype=torch.float32))
        K = nominal_intrinsics(condition.shape[-1], fov, condition.device)
        warped, visibility, coords = forward_splat(condition.float(), z, K, R, t, background=background)
    return torch.cat([warped, visibility, coords], dim=1)


def pathway_input(
    x_t: torch.Tensor,
    concat: torch.Tensor,
    d_elevation: torch.Tensor,
    d_azimuth: torch.Tensor,
    d_radius: torch.Tensor,
    pathways: Sequence[str],
    fov: float = RAY_FOV,
    unconditional: torch.Tensor | None = None,
    cond_elevation: torch.Tensor | None = None,
    depth: torch.Tensor | None = None,
) -> tuple[torch.Tensor, torch.Tensor | None]:
    """The UNet input and class label of a pathway model, one place for training and inference.

    Args:
        x_t: noisy target ``(B, C, S, S)``.
        concat: condition image latent ``(B, C', S, S)``.
        d_elevation, d_azimuth, d_radius: the relative viewpoint condition → target ``(B,)``
            (radians, radians, object units); the ray maps and the warp use it directly, the FiLM
            label is its Zero123 camera vector (:func:`gen2sm.backbones.camera.camera_embedding`).
        pathways: the model's declared pathways.
        fov: field of view of the ray maps.
        unconditional: optional bool ``(B,)``: rows whose condition image, rays and class label are
            zeroed (the classifier-free-guidance branch, also condition dropout in training).
        cond_elevation: absolute condition elevations, radians ``(B,)``, for the ray and warp geometry.
        depth: ``(B, 1, S, S)`` condition depth, required by ``camera_splat`` (the model's depth network's).

    Returns:
        ``(input (B, C + C' [+ 6 rays] [+ 4 warp] [+ 6 splat], S, S), class_labels (B, 4) or None)`` in ``x_t``'s dtype.

    Raises:
        ValueError: ``camera_splat`` without ``depth``.
    """
    parts = [x_t, concat.to(x_t.dtype)]
    keep = None if unconditional is None else (~unconditional).to(x_t.dtype).view(-1, 1, 1, 1)
    if keep is not None:
        parts[1] = parts[1] * keep
    de, da, dr = d_elevation.float(), d_azimuth.float(), d_radius.float()
    if "camera_rays" in pathways:
        rays = plucker_rays(de, da, dr, x_t.shape[-1], fov, cond_elevation).to(x_t.dtype)
        parts.append(rays if keep is None else rays * keep)
    if "camera_warp" in pathways:
        warped, mask = sphere_warp(concat, de, da, dr, fov, cond_elevation=cond_elevation)
        maps = torch.cat([warped, mask], dim=1).to(x_t.dtype)
        parts.append(maps if keep is None else maps * keep)
    if "camera_splat" in pathways:
        if depth is None:
            raise ValueError("the camera_splat pathway needs the condition's depth (depth=, from the model's depth network)")
        maps = depth_splat(concat, depth, de, da, dr, fov, cond_elevation).to(x_t.dtype)
        parts.append(maps if keep is None else maps * keep)
    labels = None
    if "camera_film" in pathways:
        labels = camera_embedding(de, da, dr).to(x_t.dtype)
        if keep is not None:
            labels = labels * keep.view(-1, 1)
    return torch.cat(parts, dim=1), labels

