r"""Posed views of real objects and the (reference, query) pairs evaluated on them.

Every dataset reader (:mod:`gen2sm.data.e2vg` for E2VG's GSO and NAVI sets, :mod:`gen2sm.data.folder`
for one's own photos) returns one :class:`ObjectViews` per object: its images, optional masks, the
pixel intrinsics ``K`` and the **OpenCV world-to-camera** pose of each image (``x_cam = R x_world + t``,
the convention of :mod:`gen2sm.geometry`). :func:`sample_pairs` draws pairs from it as E2VG does and
returns :class:`PosePair` s, whose ground truth is the relative rotation ``R_q R_rᵀ`` (reference camera
→ query camera, as :func:`gen2sm.geometry.relative_rotation` estimates it).

Elevations are known only where the object frame is **z-up with the object at the origin**
(:attr:`ObjectViews.z_up`; e.g. GSO renders): then they are the cameras' elevations above the xy-plane
(:func:`gen2sm.geometry.pose_to_viewpoint`); otherwise ``None``.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from gen2sm import geometry

__all__ = ["ObjectViews", "PosePair", "check_pose", "stack_poses", "e2vg_pair_indices", "sample_pairs"]


def check_pose(pose: np.ndarray, where: str, atol: float = 1e-3) -> np.ndarray:
    """A ``(4, 4)`` float64 world-to-camera pose from a ``(3, 4)`` or ``(4, 4)`` one, checked.

    Raises:
        ValueError: a wrong shape, non-finite values, or a rotation block that is not a rotation
            (``RᵀR ≠ I`` or ``det R ≠ 1`` beyond ``atol``); the message names ``where``.
    """
    P = np.asarray(pose, dtype=np.float64)
    if P.shape not in ((3, 4), (4, 4)):
        raise ValueError(f"{where}: a pose must be a 3x4 or 4x4 world-to-camera matrix, got shape {P.shape}")
    if not np.isfinite(P).all():
        raise ValueError(f"{where}: the pose has non-finite values")
    R = P[:3, :3]
    if np.abs(R.T @ R - np.eye(3)).max() > atol or abs(np.linalg.det(R) - 1.0) > atol:
        raise ValueError(f"{where}: the pose's 3x3 block is not a rotation (RᵀR = I, det R = 1); "
                         "is it camera-to-world, scaled, or transposed?")
    out = np.eye(4)
    out[:3] = P[:3]
    return out


@dataclasses.dataclass
class ObjectViews:
    """The posed images of one object.

    Attributes:
        name: object id (unique within a dataset).
        images: image files, in pose order.
        poses: ``(V, 4, 4)`` float64 OpenCV world-to-camera poses.
        K: ``(V, 3, 3)`` float64 pixel intrinsics, or ``None`` (gen2sm's default K is then used).
        masks: mask files (same order), or ``None`` (alpha channel or non-white pixels).
        z_up: whether the object frame is z-up with the object at the origin (elevations known).
        reference: the reference image index the dataset prescribes (E2VG's ``Q0``), or ``None``.
        source: where the object comes from, if the dataset says (the folder format's ``"object"``:
            for rendered datasets the mesh name, which the test-only oracle backbone needs).
    """

    name: str
    images: list[Path]
    poses: np.ndarray
    K: np.ndarray | None = None
    masks: list[Path] | None = None
    z_up: bool = False
    reference: int | None = None
    source: str | None = None

    def __post_init__(self) -> None:
        n = len(self.images)
        self.poses = np.asarray(self.poses, dtype=np.float64)
        if self.poses.shape != (n, 4, 4):
            raise ValueError(f"{self.name}: {n} images but poses of shape {self.poses.shape} (want ({n}, 4, 4))")
        if self.K is not None:
            self.K = np.asarray(self.K, dtype=np.float64)
            if self.K.shape != (n, 3, 3):
                raise ValueError(f"{self.name}: {n} images but K of shape {self.K.shape} (want ({n}, 3, 3))")
        if self.masks is not None and len(self.masks) != n:
            raise ValueError(f"{self.name}: {n} images but {len(self.masks)} masks")
        if self.reference is not None and not 0 <= self.reference < n:
            raise ValueError(f"{self.name}: reference index {self.reference} outside 0..{n - 1}")

    def __len__(self) -> int:
        return len(self.images)

    def check_files(self) -> None:
        """Raise a ValueError naming the first image or mask that does not exist."""
        for kind, files in (("image", self.images), ("mask", self.masks or [])):
            for f in files:
                if not Path(f).is_file():
                    raise ValueError(f"{self.name}: {kind} {f} is missing")

    def elevation(self, index: int) -> float | None:
        """Elevation (degrees) of camera ``index`` where the frame is z-up, else ``None``."""
        if not self.z_up:
            return None
        el, _, _ = geometry.pose_to_viewpoint(self.poses[index])
        return float(el)


@dataclasses.dataclass(frozen=True)
class PosePair:
    """A reference and a query view of one object with their ground truth.

    Attributes:
        object: the object id.
        reference, query: image files.
        reference_index, query_index: indices into the object's views.
        rotation: ``(3, 3)`` float64 ground-truth relative rotation ``R_q R_rᵀ`` (reference camera →
            query camera, OpenCV).
        reference_K, query_K: ``(3, 3)`` intrinsics or ``None``.
        reference_mask, query_mask: mask files or ``None``.
        reference_elevation, query_elevation: ground-truth elevations (degrees) or ``None``.
        reference_pose, query_pose: ``(4, 4)`` world-to-camera poses in the dataset's frame (where
            the elevations are known, :func:`gen2sm.data.datasets.load_views` gives them to the
            views, which then know their looked-at viewpoints), or ``None``.
        source: the object's :attr:`ObjectViews.source`.
    """

    object: str
    reference: Path
    query: Path
    reference_index: int
    query_index: int
    rotation: np.ndarray
    reference_K: np.ndarray | None = None
    query_K: np.ndarray | None = None
    reference_mask: Path | None = None
    query_mask: Path | None = None
    reference_elevation: float | None = None
    query_elevation: float | None = None
    reference_pose: np.ndarray | None = None
    query_pose: np.ndarray | None = None
    source: str | None = None

    @property
    def viewpoint_change(self) -> float:
        """δ: the angle of the ground-truth relative rotation (its axis angle), degrees.

        gen2sm's definition of the viewpoint change that splits Table 2 (neither the paper nor the
        authors' code defines it); :attr:`camera_direction_change` is the other reading.
        """
        return float(geometry.rotation_error(self.rotation, np.eye(3)))

    @property
    def camera_direction_change(self) -> float:
        r"""δ read as the angle between the two cameras' optical axes, degrees: :math:`\arccos R_{33}`.

        ``R = R_q R_rᵀ`` maps the reference's optical axis ``e_3`` to ``R e_3`` in the query's camera
        frame, whose own axis is ``e_3``. It ignores a roll about the axes (a query rolled by 90° in
        place has a camera-direction change of 0° and a rotation angle of 90°), and for cameras that
        look at the object it is the angle between the camera directions seen from the object: two
        cameras 60° up and 180° apart in azimuth are 60° apart this way, 180° by
        :attr:`viewpoint_change`.
        """
        return float(np.degrees(np.arccos(np.clip(float(np.asarray(self.rotation)[2, 2]), -1.0, 1.0))))


def e2vg_pair_indices(n: int, reference: int, max_pairs: int = 20, seed: int = 0) -> list[tuple[int, int]]:
    """E2VG's query sampling, as in its official evaluation code: ``(reference, query)`` index pairs.

    All ``(j, i)`` with ``i ≠ j`` (row-major over ``i`` then ``j``) are shuffled with numpy's legacy
    ``RandomState(seed)``; walking the list, ``(reference, i)`` is kept when new, until ``max_pairs``.
    As in the official code the query set depends on ``n`` only, and the self-pair
    ``(reference, reference)`` can be among them.

    Example:
        >>> sorted(q for _, q in e2vg_pair_indices(3, 1))  # n <= 20: every view, the self-pair included
        [0, 1, 2]
        >>> len(e2vg_pair_indices(30, 9))
        20
    """
    if n < 1 or not 0 <= reference < n:
        raise ValueError(f"need n >= 1 views and a reference index in 0..n-1, got n={n}, reference={reference}")
    if max_pairs < 1:
        raise ValueError(f"max_pairs must be >= 1, got {max_pairs}")
    order = [(j, i) for i in range(n) for j in range(n) if i != j]
    rng = np.random.RandomState(seed)
    rng.shuffle(order)
    pairs: list[tuple[int, int]] = []
    for _, i in order:
        if (reference, i) not in pairs:
            pairs.append((reference, i))
            if len(pairs) == max_pairs:
                break
    return pairs


def sample_pairs(obj: ObjectViews, reference: int | None = None, max_pairs: int = 20, seed: int = 0,
                 include_self: bool = True) -> list[PosePair]:
    """:class:`PosePair` s of one object, sampled as E2VG does (:func:`e2vg_pair_indices`).

    Args:
        obj: the object's views.
        reference: reference index (default: the dataset's, else 0).
        max_pairs: at most this many pairs (E2VG: 20).
        seed: the shuffle's seed (E2VG: 0).
        include_self: keep a self-pair (reference = query) if the sampling draws one, as E2VG does.
    """
    ref = obj.reference if reference is None else int(reference)
    ref = 0 if ref is None else ref
    out = []
    for r, q in e2vg_pair_indices(len(obj), ref, max_pairs, seed):
        if q == r and not include_self:
            continue
        R = obj.poses[q, :3, :3] @ obj.poses[r, :3, :3].T
        out.append(PosePair(
            object=obj.name, reference=Path(obj.images[r]), query=Path(obj.images[q]), reference_index=r, query_index=q,
            rotation=R, reference_K=None if obj.K is None else obj.K[r], query_K=None if obj.K is None else obj.K[q],
            reference_mask=None if obj.masks is None else Path(obj.masks[r]),
            query_mask=None if obj.masks is None else Path(obj.masks[q]),
            reference_elevation=obj.elevation(r), query_elevation=obj.elevation(q),
            reference_pose=obj.poses[r], query_pose=obj.poses[q], source=obj.source,
        ))
    return out


def stack_poses(poses: Sequence[np.ndarray], where: str) -> np.ndarray:
    """Check and stack world-to-camera poses into ``(V, 4, 4)``."""
    return np.stack([check_pose(p, f"{where} pose {i}") for i, p in enumerate(poses)]) if len(poses) else np.zeros((0, 4, 4))
