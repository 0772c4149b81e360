r"""Conventions and camera math: viewpoints, poses, intermediate viewpoints, look-at, errors.

This module is the single place where gen2sm's conventions are written down. Every other module
converts through these functions; tests pin each convention with a known answer.

Conventions
-----------
**Object frame.** z is up; the object sits at the origin.

**Viewpoint.** A camera at elevation :math:`\theta` (degrees above the xy-plane), azimuth
:math:`\phi` (degrees, :math:`\mathrm{atan2}(y, x)` of the camera centre, i.e. counter-clockwise
seen from +z) and distance :math:`r` has its centre at

.. math:: C = r\,(\cos\theta\cos\phi,\ \cos\theta\sin\phi,\ \sin\theta),

looks at the origin and has no roll: the image "up" is the projection of world +z.

**Poses** are OpenCV world-to-camera: :math:`x_{cam} = R\,x_{world} + t`, camera x right, y down,
z forward. For the viewpoint above, the rows of :math:`R` are

========  ==========================================================
row 0     right    :math:`(-\sin\phi,\ \cos\phi,\ 0)`
row 1     down     :math:`(\sin\theta\cos\phi,\ \sin\theta\sin\phi,\ -\cos\theta)`
row 2     forward  :math:`(-\cos\theta\cos\phi,\ -\cos\theta\sin\phi,\ -\sin\theta)`
========  ==========================================================

and :math:`t = (0, 0, r)`. Increasing the azimuth moves the camera along its own +x (to the right).
This is the official Gen2SM/E2VG ``xyz2pose`` convention.

**Reference frame.** The reference camera has azimuth 0 by definition; every other azimuth
(intermediate views, query) is relative to it. Elevations are absolute.

**Relative rotation.** :func:`relative_rotation` returns :math:`R_{rel} = R_q R_r^\top`, which maps
reference-camera coordinates to query-camera coordinates (both OpenCV), with the look-at warps of
both images undone:

.. math:: R_{rel} = R_{rect,q}^\top\, R(\theta_q, \phi_q)\, R(\theta_r, 0)^\top\, R_{rect,r}.

**Upright and roll** (:func:`camera_rotation`). The look-at warp turns an off-centre camera, which
adds a small roll about the new optical axis that a viewpoint cannot hold. ``upright="looked_at"``
(the official reading) ignores it; ``upright="image"`` assumes the *original* image upright (world
up projects to image up, as for renders), solves the original camera in closed form and is exact.
A view may also be prepared with an in-plane **roll** :math:`\rho` (:func:`gen2sm.images.load_view`:
:math:`x_{new} = R_z(\rho)\,x_{orig}`, the content turned clockwise on the screen by :math:`\rho`);
a camera rendered with roll :math:`\psi` (:math:`R = R_z(\psi) R(\theta, \phi)`) is undone by
:math:`\rho = -\psi`.

**Views from below.** Elevations lie in [-90°, 90°]; a negative elevation is a camera below the
object's xy-plane, looking up, still upright. Zero123's camera vector carries the negative polar
delta and Stable Zero123's the condition's polar angle :math:`90° - \theta` (above 90° from below;
:mod:`gen2sm.backbones.camera`).

**Rotation error** is the geodesic angle of :math:`R_{gt}^\top R_{pred}` in degrees.

**Units.** Degrees at every function of this module (the user-facing unit); backbones work in
radians internally.

Functions accept Python numbers, numpy arrays or tensors with any leading batch shape and return
tensors (``float64`` unless a floating tensor came in). They are differentiable in their angles.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np
import torch

from gen2sm._checks import as_float_tensor, check_finite, check_positive_int, check_shape

__all__ = [
    "GOLDEN_RATIO_CONJUGATE",
    "viewpoint_to_rotation",
    "viewpoint_to_pose",
    "camera_center",
    "rotation_to_viewpoint",
    "pose_to_viewpoint",
    "rotation_x",
    "rotation_y",
    "rotation_z",
    "fibonacci_viewpoints",
    "look_at_rotation",
    "relative_rotation",
    "camera_rotation",
    "UPRIGHT_MODELS",
    "rotation_error",
    "accuracy",
    "wrap_azimuth",
    "azimuth_difference",
]

#: :math:`(\sqrt5 - 1)/2`, the azimuth increment (in turns) of the Fibonacci hemisphere.
GOLDEN_RATIO_CONJUGATE = (math.sqrt(5.0) - 1.0) / 2.0


def _angles(elevation: Any, azimuth: Any) -> tuple[torch.Tensor, torch.Tensor]:
    el = as_float_tensor(elevation, "elevation")
    az = as_float_tensor(azimuth, "azimuth")
    if az.dtype != el.dtype:
        dtype = torch.promote_types(el.dtype, az.dtype)
        el, az = el.to(dtype), az.to(dtype)
    el, az = torch.broadcast_tensors(el, az)
    check_finite(el.detach(), "elevation")
    check_finite(az.detach(), "azimuth")
    return torch.deg2rad(el), torch.deg2rad(az)


def viewpoint_to_rotation(elevation: Any, azimuth: Any) -> torch.Tensor:
    r"""World-to-camera rotation of the camera at a viewpoint, looking at the origin, no roll.

    Args:
        elevation: degrees above the xy-plane, shape ``(*)``.
        azimuth: degrees, counter-clockwise from +x seen from +z, shape broadcastable with elevation.

    Returns:
        OpenCV world-to-camera rotation, shape ``(*, 3, 3)``.

    Example:
        >>> viewpoint_to_rotation(0.0, 0.0)  # camera on +x looking at -x, image right = +y
        tensor([[-0., 1., 0.],
                [ 0., 0., -1.],
                [-1., -0., -0.]], dtype=torch.float64)
    """
    th, ph = _angles(elevation, azimuth)
    st, ct, sp, cp = torch.sin(th), torch.cos(th), torch.sin(ph), torch.cos(ph)
    zero = torch.zeros_like(th)
    row0 = torch.stack([-sp, cp, zero], dim=-1)
    row1 = torch.stack([st * cp, st * sp, -ct], dim=-1)
    row2 = torch.stack([-ct * cp, -ct * sp, -st], dim=-1)
    return torch.stack([row0, row1, row2], dim=-2)


def viewpoint_to_pose(elevation: Any, azimuth: Any, radius: Any = 1.0) -> torch.Tensor:
    """World-to-camera pose ``[R | t; 0 0 0 1]`` of the camera at a viewpoint (OpenCV).

    Args:
        elevation: degrees, shape ``(*)``.
        azimuth: degrees, shape ``(*)``.
        radius: distance of the camera centre from the origin, shape ``(*)``.

    Returns:
        Tensor of shape ``(*, 4, 4)`` with ``t = (0, 0, radius)``.
    """
    r = as_float_tensor(radius, "radius")
    el, az = (as_float_tensor(x, n) for x, n in ((elevation, "elevation"), (azimuth, "azimuth")))
    el, az, r = torch.broadcast_tensors(el, az, r.to(torch.promote_types(el.dtype, r.dtype)))
    R = viewpoint_to_rotation(el, az)
    r = r.to(R.dtype)
    pose = torch.zeros(*R.shape[:-2], 4, 4, dtype=R.dtype, device=R.device)
    pose[..., :3, :3] = R
    pose[..., 2, 3] = r
    pose[..., 3, 3] = 1.0
    return pose


def camera_center(elevation: Any, azimuth: Any, radius: Any = 1.0) -> torch.Tensor:
    r"""Camera centre :math:`r(\cos\theta\cos\phi, \cos\theta\sin\phi, \sin\theta)`, shape ``(*, 3)``."""
    th, ph = _angles(elevation, azimuth)
    r = as_float_tensor(radius, "radius").to(th.dtype)
    return r[..., None] * torch.stack(
        [torch.cos(th) * torch.cos(ph), torch.cos(th) * torch.sin(ph), torch.sin(th)], dim=-1
    )


def rotation_to_viewpoint(rotation: Any, wrap: bool = True) -> tuple[torch.Tensor, torch.Tensor]:
    """Viewpoint of a camera from its world-to-camera rotation, assuming it looks at the origin.

    The direction from the object to the camera is ``v = -R[2, :]``; elevation ``asin(v_z)`` and
    azimuth ``atan2(v_y, v_x)`` (official ``R_or_pose__2__elev_azim_inDeg``).

    Args:
        rotation: shape ``(*, 3, 3)`` (a ``(*, 3, 4)`` or ``(*, 4, 4)`` pose also works).
        wrap: wrap the azimuth to ``[0, 360)``; otherwise it lies in ``(-180, 180]``.

    Returns:
        ``(elevation, azimuth)`` in degrees, each of shape ``(*)``.
    """
    R = as_float_tensor(rotation, "rotation")
    check_shape(R, (None, None), "rotation")
    if R.shape[-2] < 3 or R.shape[-1] < 3:
        raise ValueError(f"rotation must be (..., 3, 3), (..., 3, 4) or (..., 4, 4), got {tuple(R.shape)}")
    v = -R[..., 2, :3]
    elevation = torch.rad2deg(torch.asin(v[..., 2].clamp(-1.0, 1.0)))
    azimuth = torch.rad2deg(torch.atan2(v[..., 1], v[..., 0]))
    if wrap:
        azimuth = wrap_azimuth(azimuth)
    else:
        azimuth = torch.where(azimuth <= -180.0, azimuth + 360.0, azimuth)
    return elevation, azimuth


def pose_to_viewpoint(pose: Any, wrap: bool = True) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Viewpoint ``(elevation, azimuth, radius)`` of a world-to-camera pose of shape ``(*, 3|4, 4)``.

    Elevation and azimuth come from the optical axis (as :func:`rotation_to_viewpoint`); the radius
    is the distance of the camera centre ``-R^T t`` from the origin.
    """
    P = as_float_tensor(pose, "pose")
    if P.ndim < 2 or P.shape[-2] not in (3, 4) or P.shape[-1] != 4:
        raise ValueError(f"pose must have shape (..., 3, 4) or (..., 4, 4), got {tuple(P.shape)}")
    R, t = P[..., :3, :3], P[..., :3, 3]
    elevation, azimuth = rotation_to_viewpoint(R, wrap=wrap)
    center = -(R.transpose(-1, -2) @ t[..., None])[..., 0]
    return elevation, azimuth, torch.linalg.vector_norm(center, dim=-1)


def _axis_rotation(angle: Any, axis: int, name: str) -> torch.Tensor:
    a = torch.deg2rad(as_float_tensor(angle, name))
    c, s = torch.cos(a), torch.sin(a)
    one, zero = torch.ones_like(a), torch.zeros_like(a)
    if axis == 0:
        rows = [[one, zero, zero], [zero, c, -s], [zero, s, c]]
    elif axis == 1:
        rows = [[c, zero, s], [zero, one, zero], [-s, zero, c]]
    else:
        rows = [[c, -s, zero], [s, c, zero], [zero, zero, one]]
    return torch.stack([torch.stack(r, dim=-1) for r in rows], dim=-2)


def rotation_x(angle: Any) -> torch.Tensor:
    """Right-handed rotation about x by ``angle`` degrees, shape ``(*, 3, 3)``."""
    return _axis_rotation(angle, 0, "angle")


def rotation_y(angle: Any) -> torch.Tensor:
    """Right-handed rotation about y by ``angle`` degrees, shape ``(*, 3, 3)``."""
    return _axis_rotation(angle, 1, "angle")


def rotation_z(angle: Any) -> torch.Tensor:
    """Right-handed rotation about z by ``angle`` degrees, shape ``(*, 3, 3)``."""
    return _axis_rotation(angle, 2, "angle")


def fibonacci_viewpoints(n: int, band: Sequence[float] = (0.0, 90.0)) -> tuple[torch.Tensor, torch.Tensor]:
    r"""The ``n`` intermediate viewpoints on the upper hemisphere, as the official code builds them, or on a band.

    A Fibonacci sphere of ``2n`` points, keeping its upper half: for :math:`k = n \ldots 2n-1`,
    :math:`z = k/n - 1`, elevation :math:`\theta = \mathrm{asin}(z)` (absolute, from 0° up to
    :math:`\mathrm{asin}(1 - 1/n)`), azimuth :math:`\phi = 360° \cdot (k\,\varphi \bmod 1)` with
    :math:`\varphi = (\sqrt5-1)/2`, relative to the reference. View ``i`` is ``k = n + i``.

    Another elevation ``band`` :math:`[\theta_{lo}, \theta_{hi}]` spreads the same azimuths evenly in
    area over it: :math:`z_i = \sin\theta_{lo} + (\sin\theta_{hi} - \sin\theta_{lo})\,i/n`; the
    default ``(0, 90)`` is the official hemisphere exactly, ``(-90, 90)`` the whole sphere (views from
    below, for queries from below).

    Args:
        n: number of intermediate views.
        band: ``(lo, hi)`` elevations in degrees, ``-90 <= lo < hi <= 90``.

    Returns:
        ``(elevation, azimuth)`` in degrees, each ``float64`` of shape ``(n,)``, azimuth in [0, 360).

    Example:
        >>> el, az = fibonacci_viewpoints(64)
        >>> round(float(el[1]), 2), round(float(az[0]), 1), round(float(az[1]), 1)
        (0.9, 199.5, 62.0)
    """
    n = check_positive_int(n, "n (the number of intermediate views)", integral_floats=False)
    try:
        lo, hi = (float(v) for v in band)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"band must be (lo, hi) elevations in degrees, got {band!r}") from exc
    if not (-90.0 <= lo < hi <= 90.0):
        raise ValueError(f"band must satisfy -90 <= lo < hi <= 90 degrees, got {(lo, hi)}")
    k = torch.arange(n, 2 * n, dtype=torch.float64)
    if (lo, hi) == (0.0, 90.0):
        z = k / n - 1.0  # the official values, bit for bit
    else:
        z_lo, z_hi = math.sin(math.radians(lo)), math.sin(math.radians(hi))
        z = z_lo + (z_hi - z_lo) * (k - n) / n
    elevation = torch.rad2deg(torch.asin(z.clamp(-1.0, 1.0)))
    azimuth = torch.rad2deg(torch.remainder(2.0 * math.pi * k * GOLDEN_RATIO_CONJUGATE, 2.0 * math.pi))
    return elevation, azimuth


def look_at_rotation(bbox: Sequence[float] | np.ndarray, K: Any, exact: bool = False) -> torch.Tensor:
    r"""Rotation that turns a camera so that it looks at the centre of a bounding box (the look-at warp's).

    With :math:`c` the bbox centre, :math:`f = (f_x + f_y)/2` and :math:`(u, v) = (c - (c_x, c_y))/f`,
    the official rotation is :math:`R_{rect} = R_x(\mathrm{atan}\,v)\,R_y(-\mathrm{atan}\,u)`: it maps
    the ray through :math:`c` onto the optical axis exactly in x and up to a second-order residual in
    y. ``exact=True`` uses :math:`R_x(\mathrm{atan2}(v, \sqrt{1+u^2}))` instead, which is exact.

    The warped ("looked-at") camera satisfies :math:`x_{warp} = R_{rect}\,x_{orig}`; a pose
    :math:`P_w` of the warped camera is :math:`R_{rect}^\top P_w` for the original one.

    Args:
        bbox: ``[x1, y1, x2, y2]`` in pixels, max indices inclusive.
        K: intrinsics, shape ``(3, 3)``.
        exact: use the exact rotation instead of the official approximation.

    Returns:
        ``float64`` tensor of shape ``(3, 3)``.
    """
    try:
        box = np.asarray(bbox, dtype=np.float64).reshape(-1)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"bbox must be [x1, y1, x2, y2] numbers, got {bbox!r}") from exc
    if box.shape != (4,):
        raise ValueError(f"bbox must be [x1, y1, x2, y2], got shape {box.shape}")
    check_finite(box, "bbox")
    Km = as_float_tensor(K, "K", torch.float64)
    if tuple(Km.shape) != (3, 3):
        raise ValueError(f"K must have shape (3, 3), got {tuple(Km.shape)}")
    check_finite(Km, "K")
    if float(Km[0, 0]) <= 0 or float(Km[1, 1]) <= 0:
        raise ValueError(f"K must have positive focal lengths, got fx={float(Km[0, 0])}, fy={float(Km[1, 1])}")
    f = 0.5 * (float(Km[0, 0]) + float(Km[1, 1]))
    u = (0.5 * (box[0] + box[2]) - float(Km[0, 2])) / f
    v = (0.5 * (box[1] + box[3]) - float(Km[1, 2])) / f
    pitch = math.atan2(v, math.sqrt(1.0 + u * u)) if exact else math.atan(v)
    return rotation_x(math.degrees(pitch)) @ rotation_y(-math.degrees(math.atan(u)))


#: how the roll of an estimated camera is read (:func:`camera_rotation`)
UPRIGHT_MODELS = ("looked_at", "image")


def _upright_original(elevation: torch.Tensor, azimuth: torch.Tensor, rect: torch.Tensor) -> torch.Tensor:
    r"""Rotation :math:`R_0` of the upright camera whose look-at warp ``rect`` has viewpoint ``(θ, φ)``.

    With :math:`d = R_{rect}^\top e_z` (the warped optical axis in the original camera's frame) and
    :math:`R_0 = R(\theta_0, \phi_0)`, the warped camera's direction has
    :math:`\sin\theta = d_y\cos\theta_0 + d_z\sin\theta_0 = A\sin(\theta_0 + \beta)`
    (:math:`A = \sqrt{d_y^2 + d_z^2}`, :math:`\beta = \mathrm{atan2}(d_y, d_z)`), and its azimuth is
    :math:`\phi_0 + \alpha(\theta_0)`, a world-z rotation commuting with everything else.
    """
    d = rect[..., 2, :]
    A = torch.sqrt(d[..., 1] ** 2 + d[..., 2] ** 2)
    beta = torch.atan2(d[..., 1], d[..., 2])
    th0 = torch.asin((torch.sin(torch.deg2rad(elevation)) / A).clamp(-1.0, 1.0)) - beta
    R00 = viewpoint_to_rotation(torch.rad2deg(th0), torch.zeros_like(th0))
    v = -(R00.transpose(-1, -2) @ d[..., None])[..., 0]  # object -> camera direction at phi0 = 0
    alpha = torch.rad2deg(torch.atan2(v[..., 1], v[..., 0]))
    return viewpoint_to_rotation(torch.rad2deg(th0), azimuth - alpha)


def camera_rotation(
    elevation: Any, azimuth: Any, rect: Any = None, roll: Any = 0.0, upright: str = "looked_at"
) -> torch.Tensor:
    r"""World-to-camera rotation of the **original** camera of an image whose looked-at camera has viewpoint ``(θ, φ)``.

    A prepared image is the original image warped by the look-at rotation ``rect`` (after an optional
    in-plane ``roll``: :func:`gen2sm.images.load_view`), :math:`x_{warp} = R_{rect} R_z(\rho)\,x_{orig}`.
    An estimated viewpoint says where the warped camera looks; its **roll** about that direction is
    a convention, ``upright``:

    * ``"looked_at"`` (the official code's): the warped camera has no roll,
      :math:`R = R_z(\rho)^\top R_{rect}^\top R(\theta, \phi)`;
    * ``"image"``: the original image is upright (world up projects to image up, as in renders and
      most photographs): :math:`R = R_z(\rho)^\top R_0`, with :math:`R_0` the no-roll camera whose warp by
      ``rect`` looks in the direction ``(θ, φ)`` (solved in closed form). The warp of an off-centre
      object then carries the small roll the no-roll viewpoint cannot represent, and a perfect
      viewpoint gives the exact rotation.

    Both agree when ``rect`` is the identity. The roll is undone in both.

    Args:
        elevation: degrees, shape ``(*)``.
        azimuth: degrees, shape ``(*)``.
        rect: look-at rotation of the (rolled) image, ``(*, 3, 3)``; identity if ``None``.
        roll: in-plane roll :math:`\rho` applied before the look-at, degrees, shape ``(*)``.
        upright: ``"looked_at"`` or ``"image"`` (:data:`UPRIGHT_MODELS`).

    Returns:
        Tensor of shape ``(*, 3, 3)``.
    """
    if upright not in UPRIGHT_MODELS:
        raise ValueError(f"upright must be one of {UPRIGHT_MODELS}, got {upright!r}")
    el = as_float_tensor(elevation, "elevation")
    az = as_float_tensor(azimuth, "azimuth", el.dtype)
    el, az = torch.broadcast_tensors(el, az)
    R_rect = None
    if rect is not None:
        R_rect = as_float_tensor(rect, "rect", el.dtype)
        check_shape(R_rect, (3, 3), "rect")
    if R_rect is None:
        R = viewpoint_to_rotation(el, az)
    elif upright == "looked_at":
        R = R_rect.transpose(-1, -2) @ viewpoint_to_rotation(el, az)
    else:
        el_b, az_b = (x.expand(R_rect.shape[:-2]) if x.ndim < R_rect.ndim - 2 else x for x in (el, az))
        R = _upright_original(el_b, az_b, R_rect.expand(*el_b.shape, 3, 3))
    rho = as_float_tensor(roll, "roll", R.dtype)
    check_finite(rho.detach(), "roll")
    if bool((rho != 0).any()):
        R = rotation_z(rho).to(R.dtype).transpose(-1, -2) @ R
    return R


def relative_rotation(
    reference_elevation: Any,
    query_elevation: Any,
    query_azimuth: Any,
    reference_rect: Any = None,
    query_rect: Any = None,
    upright: str = "looked_at",
    query_roll: Any = 0.0,
    reference_roll: Any = 0.0,
) -> torch.Tensor:
    r"""Rotation from reference-camera to query-camera coordinates (OpenCV), look-at warps undone.

    :math:`R_{rel} = R_q R_r^\top` with each camera's :func:`camera_rotation` (the reference at
    azimuth 0). With the default ``upright="looked_at"`` this is the official
    :math:`R_{rel} = R_{rect,q}^\top\,R(\theta_q, \phi_q)\,R(\theta_r, 0)^\top\,R_{rect,r}`: the
    estimated viewpoints describe the warped (looked-at) cameras, whose rotations are then mapped back
    to the original ones with the transposed look-at rotations. ``upright="image"`` reads the warped
    cameras' roll from the originals being upright (exact for renders; :func:`camera_rotation`).

    Args:
        reference_elevation: degrees, shape ``(*)``.
        query_elevation: degrees, shape ``(*)``.
        query_azimuth: degrees, relative to the reference, shape ``(*)``.
        reference_rect: look-at rotation of the reference, ``(*, 3, 3)``; identity if ``None``.
        query_rect: look-at rotation of the query, ``(*, 3, 3)``; identity if ``None``.
        upright: ``"looked_at"`` or ``"image"`` (:func:`camera_rotation`).
        query_roll: the query's in-plane roll, degrees (``View.roll``; :func:`gen2sm.images.load_view`).
        reference_roll: the reference's, degrees.

    Returns:
        Tensor of shape ``(*, 3, 3)``.
    """
    if query_rect is not None:
        check_shape(as_float_tensor(query_rect, "query_rect"), (3, 3), "query_rect")
    if reference_rect is not None:
        check_shape(as_float_tensor(reference_rect, "reference_rect"), (3, 3), "reference_rect")
    Rq = camera_rotation(query_elevation, query_azimuth, query_rect, query_roll, upright)
    ref_el = as_float_tensor(reference_elevation, "e")
    Rr = camera_rotation(ref_el, torch.zeros_like(ref_el), reference_rect, reference_roll, upright).to(Rq.dtype)
    return Rq @ Rr.transpose(-1, -2)


def rotation_error(rotation_pred: Any, rotation_gt: Any) -> torch.Tensor:
    r"""Geodesic angle in degrees between two rotations: the angle of :math:`R_{gt}^\top R_{pred}`.

    Computed as :math:`\mathrm{acos}(\mathrm{clip}((\mathrm{tr}(R_{gt}^\top R_{pred}) - 1)/2, -1, 1))`,
    the same angle as the official ``compute_angular_error``.

    Args:
        rotation_pred: shape ``(*, 3, 3)``.
        rotation_gt: shape ``(*, 3, 3)``.

    Returns:
        Errors in degrees, shape ``(*)``.
    """
    Rp = as_float_tensor(rotation_pred, "rotation_pred")
    Rg = as_float_tensor(rotation_gt, "rotation_gt", Rp.dtype)
    check_shape(Rp, (3, 3), "rotation_pred")
    check_shape(Rg, (3, 3), "rotation_gt")
    trace = (Rg.transpose(-1, -2) @ Rp).diagonal(dim1=-2, dim2=-1).sum(-1)
    return torch.rad2deg(torch.acos(((trace - 1.0) / 2.0).clamp(-1.0, 1.0)))


def accuracy(errors: Any, thresholds: Sequence[float] = (5.0, 10.0, 15.0, 30.0)) -> dict[str, float]:
    """Fraction of errors strictly below each threshold, keyed ``"acc<threshold>"``.

    Example:
        >>> accuracy([1.0, 12.0, 40.0], thresholds=(15, 30))
        {'acc15': 0.6666666666666666, 'acc30': 0.6666666666666666}
    """
    e = as_float_tensor(errors, "errors").reshape(-1)
    if e.numel() == 0:
        raise ValueError("errors is empty; accuracy needs at least one error")
    check_finite(e, "errors")
    return {f"acc{float(t):g}": float((e < float(t)).double().mean()) for t in thresholds}


def wrap_azimuth(azimuth: Any) -> torch.Tensor:
    """Azimuth in degrees wrapped to ``[0, 360)``."""
    a = as_float_tensor(azimuth, "azimuth")
    w = torch.remainder(a, 360.0)
    return torch.where(w >= 360.0, w - 360.0, w)


def azimuth_difference(a: Any, b: Any) -> torch.Tensor:
    """Signed difference ``a - b`` of azimuths in degrees, wrapped to ``(-180, 180]``."""
    d = torch.remainder(as_float_tensor(a, "a") - as_float_tensor(b, "b"), 360.0)
    return torch.where(d > 180.0, d - 360.0, d)
