r"""One entry point for every posed dataset: :func:`read_dataset` and :func:`dataset_pairs`.

``kind`` (default ``"auto"``, decided from the tree):

* ``"gso"`` — E2VG's GSO renders (``GSO_<name>/`` folders; :func:`gen2sm.data.e2vg.read_gso`);
* ``"navi"`` — NAVI v1.0 (``<object>/<scene>/annotations.json``; :func:`gen2sm.data.e2vg.read_navi`);
* ``"folder"`` — gen2sm's folder format or a COLMAP text model (:mod:`gen2sm.data.folder`): the
  path is one object folder (``poses.json`` or ``sparse/``) or a folder of such object folders.

Pairs are sampled per object as E2VG does (:func:`gen2sm.data.pose_pairs.sample_pairs`: seeded, at
most 20 per object, from the dataset's reference view) and serialise to JSON lines
(:func:`pair_to_dict`, :func:`pair_from_dict`; ``gen2sm pairs`` writes them).
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

import numpy as np

from gen2sm.data.pose_pairs import ObjectViews, PosePair, sample_pairs

__all__ = ["KINDS", "detect_kind", "read_dataset", "dataset_pairs", "pair_to_dict", "pair_from_dict", "load_views", "load_pair_view",
           "camera_viewpoint"]

KINDS = ("gso", "navi", "folder")


def _is_object_folder(p: Path) -> bool:
    return (p / "poses.json").is_file() or (p / "sparse" / "images.txt").is_file()


def detect_kind(root: str | Path) -> str:
    """The dataset kind of a tree (module docstring).

    Raises:
        ValueError: the path does not exist or matches no layout.
    """
    base = Path(root)
    if not base.is_dir():
        raise ValueError(f"dataset {base} does not exist")
    if _is_object_folder(base) or any(_is_object_folder(d) for d in base.iterdir() if d.is_dir()):
        return "folder"
    if any(d.is_dir() and d.name.startswith("GSO_") for d in base.iterdir()):
        return "gso"
    if any(base.glob("*/*/annotations.json")):
        return "navi"
    raise ValueError(f"{base} is not a GSO, NAVI or folder-format dataset (see gen2sm.data.datasets)")


def read_dataset(root: str | Path, kind: str = "auto", objects: list[str] | None = None) -> list[ObjectViews]:
    """Every object of a dataset (``objects``: a subset by name, where the reader supports it)."""
    from gen2sm.data.e2vg import read_gso, read_navi
    from gen2sm.data.folder import read_folder

    if kind not in (*KINDS, "auto"):
        raise ValueError(f"unknown dataset kind {kind!r}; known: {['auto', *KINDS]}")
    kind = detect_kind(root) if kind == "auto" else kind
    if kind == "gso":
        return read_gso(root, objects)
    if kind == "navi":
        return read_navi(root, objects)
    base = Path(root)
    folders = [base] if _is_object_folder(base) else sorted(d for d in base.iterdir() if d.is_dir() and _is_object_folder(d))
    if objects is not None:
        folders = [f for f in folders if f.name in set(objects)]
    if not folders:
        raise ValueError(f"{base}: no object folder (poses.json or sparse/images.txt)")
    return [read_folder(f) for f in folders]


def dataset_pairs(root: str | Path, kind: str = "auto", max_pairs: int = 20, seed: int = 0,
                  objects: list[str] | None = None, include_self: bool = True) -> list[PosePair]:
    """E2VG-style pairs of every object of a dataset, object by object."""
    return [p for obj in read_dataset(root, kind, objects) for p in sample_pairs(obj, None, max_pairs, seed, include_self)]


def pair_to_dict(pair: PosePair) -> dict[str, Any]:
    """A JSON-serialisable dict of a pair (paths as strings, matrices as nested lists)."""
    def mat(a):
        return None if a is None else np.asarray(a, dtype=np.float64).tolist()

    return {
        "object": pair.object, "reference": str(pair.reference), "query": str(pair.query),
        "reference_index": pair.reference_index, "query_index": pair.query_index, "rotation": mat(pair.rotation),
        "reference_K": mat(pair.reference_K), "query_K": mat(pair.query_K),
        "reference_mask": None if pair.reference_mask is None else str(pair.reference_mask),
        "query_mask": None if pair.query_mask is None else str(pair.query_mask),
        "reference_elevation": pair.reference_elevation, "query_elevation": pair.query_elevation,
        "reference_pose": mat(pair.reference_pose), "query_pose": mat(pair.query_pose), "source": pair.source,
        "viewpoint_change": pair.viewpoint_change,
        "viewpoint_change_camera": pair.camera_direction_change,
    }


def pair_from_dict(d: dict[str, Any]) -> PosePair:
    """The inverse of :func:`pair_to_dict` (``viewpoint_change`` is recomputed, not read)."""
    def mat(a):
        return None if a is None else np.asarray(a, dtype=np.float64)

    return PosePair(
        object=str(d["object"]), reference=Path(d["reference"]), query=Path(d["query"]),
        reference_index=int(d["reference_index"]), query_index=int(d["query_index"]), rotation=mat(d["rotation"]),
        reference_K=mat(d.get("reference_K")), query_K=mat(d.get("query_K")),
        reference_mask=None if d.get("reference_mask") is None else Path(d["reference_mask"]),
        query_mask=None if d.get("query_mask") is None else Path(d["query_mask"]),
        reference_elevation=d.get("reference_elevation"), query_elevation=d.get("query_elevation"),
        reference_pose=mat(d.get("reference_pose")), query_pose=mat(d.get("query_pose")), source=d.get("source"),
    )


def load_pair_view(pair: PosePair, side: str, known_elevations: bool = True, intrinsics: str = "own", masker: Any = None) -> Any:
    """One image of a pair (``side``: ``"reference"`` or ``"query"``) as a :class:`gen2sm.images.View`.

    Where the dataset knows the elevations (a z-up frame), the view gets its pose in
    ``meta["pose"]``, so it knows its **looked-at** viewpoint (``meta["looked_at_viewpoint"]``, what
    the method estimates), and with ``known_elevations`` that looked-at elevation is set as the
    view's elevation; otherwise none is set (an elevation estimator must supply it). Such a view
    also gets its camera position ``meta["viewpoint"]`` (:func:`camera_viewpoint` of the pose)
    unless the image carries one of its own (a PNG written by
    :func:`gen2sm.data.synthetic.save_render`, whose viewpoint is kept as rendered).

    ``intrinsics``: ``"own"`` (each image with its own ``K``, gen2sm's default) or ``"reference"``
    (the query too with the reference's ``K``, as the authors' evaluation code does:
    ``gen2sm eval --protocol paper``). ``masker``: the automatic masker of an image with no mask file,
    no alpha and no white background (:func:`gen2sm.images.load_view`; ``None``: GrabCut).

    Raises:
        ValueError: a bad ``side`` or ``intrinsics``, a missing or unreadable image or mask, or an image
            whose object is too small.
    """
    from gen2sm.images import load_view

    if side not in ("reference", "query"):
        raise ValueError(f"side must be 'reference' or 'query', got {side!r}")
    if intrinsics not in ("own", "reference"):
        raise ValueError(f"intrinsics must be 'own' or 'reference', got {intrinsics!r}")
    path, mask = getattr(pair, side), getattr(pair, f"{side}_mask")
    K = pair.reference_K if intrinsics == "reference" else getattr(pair, f"{side}_K")
    elevation, pose = getattr(pair, f"{side}_elevation"), getattr(pair, f"{side}_pose")
    if not Path(path).is_file():
        raise ValueError(f"{pair.object}: image {path} is missing")
    meta = {"pose": np.asarray(pose).tolist()} if elevation is not None and pose is not None else None
    view = load_view(path, mask=None if mask is None else str(mask), K=K, meta=meta, masker=masker)
    if meta is not None and "viewpoint" not in view.meta:
        view = dataclasses.replace(view, meta={**view.meta, "viewpoint": camera_viewpoint(pose)})
    if known_elevations and elevation is not None:
        looked_at = view.meta.get("looked_at_viewpoint")
        view = view.with_elevation(float(looked_at["elevation"]) if looked_at else float(elevation))
    return view


def camera_viewpoint(pose: np.ndarray) -> dict[str, float]:
    """The camera position of a world-to-camera pose as a viewpoint: ``{"elevation", "azimuth", "radius"}``.

    The camera centre :math:`c = -R^\top t` in spherical coordinates about the world origin, the
    inverse of :func:`gen2sm.geometry.camera_center`: elevation ``asin(c_z / |c|)`` and azimuth
    ``atan2(c_y, c_x)`` in degrees (azimuth in [0, 360)), radius ``|c|``.

    Raises:
        ValueError: a pose that is not 3x4 or 4x4, or a camera at the origin.

    Example:
        >>> from gen2sm.geometry import viewpoint_to_pose
        >>> vp = camera_viewpoint(viewpoint_to_pose(30.0, 200.0, 1.8).numpy())
        >>> [round(vp[k], 6) for k in ("elevation", "azimuth", "radius")]
        [30.0, 200.0, 1.8]
    """
    P = np.asarray(pose, dtype=np.float64)
    if P.shape not in ((3, 4), (4, 4)):
        raise ValueError(f"a pose must be a 3x4 or 4x4 world-to-camera matrix, got shape {P.shape}")
    center = -P[:3, :3].T @ P[:3, 3]
    radius = float(np.linalg.norm(center))
    if not radius > 0.0:
        raise ValueError("the camera is at the world origin: its viewpoint is undefined")
    elevation = float(np.degrees(np.arcsin(np.clip(center[2] / radius, -1.0, 1.0))))
    azimuth = float(np.degrees(np.arctan2(center[1], center[0])) % 360.0)
    return {"elevation": elevation, "azimuth": azimuth, "radius": radius}


def load_views(pair: PosePair, known_elevations: bool = True) -> tuple[Any, Any]:
    """The pair's reference and query as :class:`gen2sm.images.View` s (:func:`load_pair_view`)."""
    return load_pair_view(pair, "reference", known_elevations), load_pair_view(pair, "query", known_elevations)
