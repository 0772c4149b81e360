r"""Readers of E2VG's test sets, as its official evaluation code reads them: GSO renders and NAVI photos.

gen2sm never downloads them; point the readers at your copies (E2VG's README says where to get
``gso-renderings.zip`` and NAVI v1.0, ``navi_v1.tar.gz``).

* **GSO** (:func:`read_gso`): ``ROOT/GSO_<name>/000.png, 001.png, …`` (RGBA renders, ids 0..n-1) and
  ``meta.pkl``, a pickle of ``(K, poses)`` — one 3×3 K and a list of 3×4 OpenCV world-to-camera
  poses. The pickle is read by a **restricted unpickler** that builds numpy arrays, lists and tuples
  only and refuses anything else (nothing in the file can run code). The object frame is z-up at the
  origin, so elevations are known. The reference of each object is E2VG's ``Q0`` (:data:`GSO_OBJECTS`).
* **NAVI** (:func:`read_navi`): ``ROOT/<object>/<scene>/annotations.json``, ``images/*.jpg``,
  ``masks/*.png``; each annotation has ``camera.q = [qw, qx, qy, qz]``, ``camera.t``,
  ``camera.focal_length`` (pixels), ``filename`` and ``image_size = [h, w]``; the pose is
  ``[R(q) | t]`` (object → camera, OpenCV) and ``K = [[f, 0, w // 2], [0, f, h // 2], [0, 0, 1]]``.
  The object frames are not z-up, so elevations are unknown. Objects, scenes and ``Q0`` are
  :data:`NAVI_OBJECTS`. (NAVI's JPEGs carry EXIF orientations; E2VG transposes them first, and
  :func:`gen2sm.images.read_image` applies the orientation when it reads a file.)
"""

from __future__ import annotations

import io
import json
import pickle
from pathlib import Path

import numpy as np

from gen2sm.data.pose_pairs import ObjectViews, stack_poses

__all__ = ["GSO_OBJECTS", "NAVI_OBJECTS", "read_gso", "read_navi", "safe_load_pickle", "quaternion_to_rotation"]

#: E2VG's 23 GSO objects and their reference image ``Q0`` (the folders are ``GSO_<name>``)
GSO_OBJECTS: dict[str, int] = {
    "alarm": 8, "backpack": 8, "blocks": 63, "chicken": 0, "cream": 89, "elephant": 6, "grandfather": 63,
    "grandmother": 0, "lion": 47, "lunch_bag": 8, "mario": 55, "oil": 3, "school_bus1": 63, "school_bus2": 8,
    "shoe": 71, "soap": 46, "sofa": 50, "sorter": 46, "sorting_board": 73, "teapot": 87, "toaster": 86,
    "train": 63, "turtle": 91,
}

#: E2VG's 27 NAVI objects: ``object: (scene, Q0)``
NAVI_OBJECTS: dict[str, tuple[str, int]] = {
    "chicken_racer": ("multiview_12_pixel_5", 0), "tractor_green_showpiece": ("multiview_03_pixel_6pro", 0),
    "schleich_spinosaurus_action_figure": ("multiview_10_ipad_5", 0),
    "garbage_truck_green_toy_s": ("multiview_02_pixel_6pro", 0), "can_kernel_corn": ("multiview_01_pixel_4a", 0),
    "circo_fish_toothbrush_holder_14995988": ("multiview_14_pixel_5", 0),
    "pumpkin_showpiece_s": ("multiview_00_pixel_4a", 0), "school_bus": ("multiview_10_canon_t4i", 0),
    "paper_weight_flowers_showpiece": ("multiview_03_pixel_6pro", 0),
    "remote_control_toy_car_s": ("multiview_04_pixel_6pro", 0), "schleich_hereford_bull": ("multiview_06_ipad_5", 0),
    "duck_bath_yellow_s": ("multiview_02_pixel_6pro", 0), "fire_engine_toy_red_yellow_s": ("multiview_00_pixel_4a", 0),
    "schleich_african_black_rhino": ("multiview_09_canon_t4i", 0),
    "soldier_wood_showpiece": ("multiview_04_pixel_6pro", 0), "dino_5": ("multiview_09_pixel_5", 0),
    "bunny_racer": ("multiview_00_pixel_5", 0), "schleich_lion_action_figure": ("multiview_07_pixel_5", 9),
    "water_gun_toy_yellow": ("multiview_00_pixel_4a", 3), "keywest_showpiece_s": ("multiview_02_pixel_6pro", 9),
    "well_with_leaf_roof_showpiece": ("multiview_03_pixel_6pro", 0), "steps_small_showpiece": ("multiview_04_pixel_6pro", 3),
    "welcome_sign_mushrooms": ("multiview_00_pixel_4a", 12), "schleich_bald_eagle": ("multiview_07_pixel_5", 0),
    "3d_dollhouse_sink": ("multiview_04_pixel_4xl", 27), "dino_4": ("multiview_10_pixel_4xl", 18),
    "water_gun_toy_green": ("multiview_01_pixel_4a", 9),
}

#: the only globals the restricted unpickler builds (numpy arrays and their dtypes)
_ALLOWED = {
    ("numpy.core.multiarray", "_reconstruct"), ("numpy._core.multiarray", "_reconstruct"),
    ("numpy.core.multiarray", "scalar"), ("numpy._core.multiarray", "scalar"),
    ("numpy", "ndarray"), ("numpy", "dtype"),
}


class _ArraysOnly(pickle.Unpickler):
    def find_class(self, module: str, name: str):  # noqa: D102 - the whole point of the class
        if (module, name) in _ALLOWED:
            return super().find_class(module, name)
        raise pickle.UnpicklingError(f"refusing to load {module}.{name}: only numpy arrays, lists and tuples are read")


def safe_load_pickle(path: str | Path):
    """Read a pickle of numpy arrays, lists, tuples, dicts and numbers; refuse any other object.

    Raises:
        ValueError: the file is missing, is not a pickle, or asks for another class.
    """
    p = Path(path)
    if not p.is_file():
        raise ValueError(f"{p} is missing")
    try:
        return _ArraysOnly(io.BytesIO(p.read_bytes())).load()
    except (pickle.UnpicklingError, EOFError, AttributeError, ImportError, IndexError, TypeError) as exc:
        raise ValueError(f"{p}: not a readable pickle of arrays ({exc})") from exc


def _numbered_images(folder: Path, suffix: str) -> list[Path]:
    files = sorted((f for f in folder.glob(f"*{suffix}") if f.stem.isdigit()), key=lambda f: int(f.stem))
    ids = [int(f.stem) for f in files]
    if ids != list(range(len(ids))):
        missing = sorted(set(range(max(ids, default=-1) + 1)) - set(ids))
        raise ValueError(f"{folder}: image ids must be 0..n-1; missing {missing[:5]}")
    return files


def read_gso(root: str | Path, objects: list[str] | None = None) -> list[ObjectViews]:
    """The GSO objects under ``root`` (module docstring); ``objects``: names without ``GSO_`` (default: all of E2VG's present).

    Raises:
        ValueError: a missing root or object folder, missing images, an unreadable ``meta.pkl``, a
            pose count that differs from the image count, or a pose that is not a rotation.
    """
    base = Path(root)
    if not base.is_dir():
        raise ValueError(f"GSO root {base} does not exist (unpack E2VG's gso-renderings.zip there)")
    names = objects if objects is not None else [n for n in GSO_OBJECTS if (base / f"GSO_{n}").is_dir()]
    if not names:
        raise ValueError(f"no GSO_<name> folder of E2VG's objects under {base}")
    out = []
    for name in names:
        folder = base / f"GSO_{name}"
        if not folder.is_dir():
            raise ValueError(f"GSO object folder {folder} is missing")
        images = _numbered_images(folder, ".png")
        meta = safe_load_pickle(folder / "meta.pkl")
        if not isinstance(meta, (tuple, list)) or len(meta) != 2:
            raise ValueError(f"{folder / 'meta.pkl'}: expected a (K, poses) pair")
        K, poses = np.asarray(meta[0], dtype=np.float64), list(meta[1])
        if K.shape != (3, 3):
            raise ValueError(f"{folder / 'meta.pkl'}: K must be 3x3, got {K.shape}")
        if len(poses) != len(images):
            raise ValueError(f"{folder}: {len(images)} images but {len(poses)} poses in meta.pkl")
        out.append(ObjectViews(f"GSO_{name}", images, stack_poses(poses, str(folder)), np.repeat(K[None], len(images), 0),
                               None, z_up=True, reference=GSO_OBJECTS.get(name)))
    return out


def quaternion_to_rotation(q: list[float] | np.ndarray) -> np.ndarray:
    """``(3, 3)`` rotation of a quaternion ``[w, x, y, z]`` (normalised first).

    Example:
        >>> quaternion_to_rotation([0.0, 0.0, 0.0, 1.0]).round(6).tolist()  # 180° about z
        [[-1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, 1.0]]
    """
    w, x, y, z = np.asarray(q, dtype=np.float64) / np.linalg.norm(q)
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])


def read_navi(root: str | Path, objects: list[str] | None = None) -> list[ObjectViews]:
    """The NAVI objects under ``root`` (module docstring; default: all of E2VG's present).

    Raises:
        ValueError: a missing root, scene or ``annotations.json``, an image or mask named there that
            is missing, or a malformed annotation.
    """
    base = Path(root)
    if not base.is_dir():
        raise ValueError(f"NAVI root {base} does not exist (unpack NAVI v1.0 there)")
    names = objects if objects is not None else [n for n, (s, _) in NAVI_OBJECTS.items() if (base / n / s).is_dir()]
    if not names:
        raise ValueError(f"no NAVI object/scene folder of E2VG's objects under {base}")
    out = []
    for name in names:
        scene, q0 = NAVI_OBJECTS.get(name, (None, 0))
        folder = base / name / scene if scene else None
        if folder is None or not (folder / "annotations.json").is_file():
            raise ValueError(f"NAVI: {folder or base / name} has no annotations.json")
        try:
            ann = json.loads((folder / "annotations.json").read_text())
            images, masks, poses, Ks = [], [], [], []
            for a in ann:
                cam, fname = a["camera"], a["filename"]
                h, w = (int(v) for v in a["image_size"])
                P = np.eye(4)
                P[:3, :3] = quaternion_to_rotation(cam["q"])
                P[:3, 3] = np.asarray(cam["t"], dtype=np.float64)
                f = float(cam["focal_length"])
                Ks.append(np.array([[f, 0.0, w // 2], [0.0, f, h // 2], [0.0, 0.0, 1.0]]))
                poses.append(P)
                images.append(folder / "images" / fname)
                masks.append(folder / "masks" / (Path(fname).stem + ".png"))
        except (KeyError, TypeError, ValueError) as exc:
            raise ValueError(f"{folder / 'annotations.json'}: malformed annotation ({exc})") from exc
        obj = ObjectViews(name, images, stack_poses(poses, str(folder)), np.stack(Ks), masks, z_up=False, reference=q0)
        obj.check_files()
        out.append(obj)
    return out
