r"""gen2sm's folder format for one's own posed photos, and a reader of COLMAP's text model.

One folder per object::

    OBJECT/
      images/ ...              the photos (any names; PNG with alpha, or any image)
      masks/ ...               optional object masks (non-zero = object)
      poses.json               the poses, below — or, instead of it:
      sparse/images.txt        COLMAP's text model (``colmap model_converter --output_type TXT``)
      sparse/cameras.txt

``poses.json``::

    {
      "K": [[fx, 0, cx], [0, fy, cy], [0, 0, 1]],       optional, shared by all frames
      "z_up": true,                                      optional: the world is z-up at the object
                                                         (then the elevations are known)
      "reference": 0,                                    optional reference frame index
      "object": "procedural:3",                          optional: where the object comes from
                                                         (rendered datasets: the mesh, for the oracle)
      "frames": [
        {"image": "images/000.png", "mask": "masks/000.png",     mask optional
         "pose": [[...], [...], [...]],                  3x4 or 4x4 OpenCV world-to-camera
         "K": [[...]]},                                  optional, per frame
        ...
      ]
    }

COLMAP's ``images.txt`` holds, per image, ``IMAGE_ID QW QX QY QZ TX TY TZ CAMERA_ID NAME`` (a
world-to-camera pose, OpenCV axes) and a line of 2D points (ignored); ``cameras.txt`` holds
``CAMERA_ID MODEL WIDTH HEIGHT PARAMS…``. The pinhole part of the models ``SIMPLE_PINHOLE``,
``PINHOLE``, ``SIMPLE_RADIAL``, ``RADIAL`` and ``OPENCV`` is read (distortion is ignored: undistort
first for exact intrinsics). Images are looked up in ``images/``, masks as ``masks/<stem>.png`` when
that folder exists. A COLMAP world is not z-up, so elevations are unknown.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from gen2sm.data.e2vg import quaternion_to_rotation
from gen2sm.data.pose_pairs import ObjectViews, stack_poses
from gen2sm.pixels import mask_to_uint8

__all__ = ["read_folder", "read_colmap", "render_folder_dataset"]

_COLMAP_MODELS = {"SIMPLE_PINHOLE": "f", "SIMPLE_RADIAL": "f", "RADIAL": "f", "PINHOLE": "fxfy", "OPENCV": "fxfy"}


def _matrix(value, shape: tuple[int, ...], where: str) -> np.ndarray:
    a = np.asarray(value, dtype=np.float64)
    if a.shape != shape:
        raise ValueError(f"{where}: expected a {'x'.join(map(str, shape))} matrix, got shape {a.shape}")
    return a


def read_folder(folder: str | Path) -> ObjectViews:
    """An object folder in the format of the module docstring (``poses.json`` or ``sparse/``).

    Raises:
        ValueError: no ``poses.json`` and no COLMAP model, malformed JSON, a missing image or mask,
            a pose that is not a rotation, or a K that is not 3×3.
    """
    root = Path(folder)
    if not root.is_dir():
        raise ValueError(f"object folder {root} does not exist")
    if not (root / "poses.json").is_file():
        if (root / "sparse" / "images.txt").is_file():
            return read_colmap(root)
        raise ValueError(f"{root}: no poses.json and no sparse/images.txt (see gen2sm.data.folder for the format)")
    try:
        spec = json.loads((root / "poses.json").read_text())
    except json.JSONDecodeError as exc:
        raise ValueError(f"{root / 'poses.json'} is not valid JSON: {exc}") from exc
    frames = spec.get("frames") if isinstance(spec, dict) else None
    if not frames:
        raise ValueError(f"{root / 'poses.json'}: needs a non-empty \"frames\" list")
    shared_K = spec.get("K")
    images, masks, poses, Ks = [], [], [], []
    for i, fr in enumerate(frames):
        where = f"{root / 'poses.json'} frame {i}"
        if "image" not in fr or "pose" not in fr:
            raise ValueError(f"{where}: every frame needs \"image\" and \"pose\"")
        images.append(root / fr["image"])
        masks.append(root / fr["mask"] if fr.get("mask") else None)
        poses.append(np.asarray(fr["pose"], dtype=np.float64))
        k = fr.get("K", shared_K)
        Ks.append(None if k is None else _matrix(k, (3, 3), f"{where} K"))
    if any(m is None for m in masks) and not all(m is None for m in masks):
        raise ValueError(f"{root / 'poses.json'}: give a mask for every frame or for none")
    if any(k is None for k in Ks) and not all(k is None for k in Ks):
        raise ValueError(f"{root / 'poses.json'}: give K for every frame (or a shared \"K\") or for none")
    obj = ObjectViews(root.name, images, stack_poses(poses, str(root / "poses.json")),
                      None if Ks[0] is None else np.stack(Ks), None if masks[0] is None else masks,
                      z_up=bool(spec.get("z_up", False)), reference=spec.get("reference"),
                      source=None if spec.get("object") is None else str(spec["object"]))
    obj.check_files()
    return obj


def read_colmap(folder: str | Path) -> ObjectViews:
    """An object folder with a COLMAP text model in ``sparse/`` (module docstring).

    Raises:
        ValueError: missing files, an unknown camera model, a malformed line, or a missing image.
    """
    root = Path(folder)
    cams_path, imgs_path = root / "sparse" / "cameras.txt", root / "sparse" / "images.txt"
    for p in (cams_path, imgs_path):
        if not p.is_file():
            raise ValueError(f"COLMAP model file {p} is missing")
    cameras: dict[int, np.ndarray] = {}
    for n, line in enumerate(cams_path.read_text().splitlines(), 1):
        if not line.strip() or line.startswith("#"):
            continue
        parts = line.split()
        try:
            cam_id, model, params = int(parts[0]), parts[1], [float(x) for x in parts[4:]]
        except (IndexError, ValueError) as exc:
            raise ValueError(f"{cams_path}:{n}: malformed camera line") from exc
        kind = _COLMAP_MODELS.get(model)
        if kind is None:
            raise ValueError(f"{cams_path}:{n}: camera model {model} is not read (known: {sorted(_COLMAP_MODELS)})")
        fx, fy, cx, cy = (params[0], params[0], params[1], params[2]) if kind == "f" else params[:4]
        cameras[cam_id] = np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])
    lines = [ln for ln in imgs_path.read_text().splitlines() if not ln.startswith("#")]
    entries = []
    for n in range(0, len(lines), 2):  # an image line, then its 2D points line
        parts = lines[n].split()
        if not parts:
            continue
        try:
            q, t, cam_id, name = [float(x) for x in parts[1:5]], [float(x) for x in parts[5:8]], int(parts[8]), parts[9]
        except (IndexError, ValueError) as exc:
            raise ValueError(f"{imgs_path}: malformed image line {lines[n]!r}") from exc
        if cam_id not in cameras:
            raise ValueError(f"{imgs_path}: image {name} uses camera {cam_id}, not in cameras.txt")
        P = np.eye(4)
        P[:3, :3], P[:3, 3] = quaternion_to_rotation(q), t
        entries.append((name, P, cameras[cam_id]))
    if not entries:
        raise ValueError(f"{imgs_path}: no images")
    entries.sort(key=lambda e: e[0])
    mask_dir = root / "masks"
    obj = ObjectViews(root.name, [root / "images" / e[0] for e in entries], stack_poses([e[1] for e in entries], str(imgs_path)),
                      np.stack([e[2] for e in entries]),
                      [mask_dir / (Path(e[0]).stem + ".png") for e in entries] if mask_dir.is_dir() else None, z_up=False)
    obj.check_files()
    return obj


def render_folder_dataset(objects: list[str], views: int, root: str | Path, seed: int = 0, size: int = 128,
                          elevation: tuple[float, float] = (0.0, 60.0), progress: bool = False) -> list[Path]:
    """The synthetic renderer as a dataset: ``views`` renders of each object written in the folder format.

    Viewpoints: elevation uniform in ``elevation``, azimuth uniform, radius 1.8, seeded per object;
    each object gets ``ROOT/<name>/images/NNN.png`` (with the render's metadata), ``masks/NNN.png``
    and a ``poses.json`` with K, the world-to-camera poses and ``"z_up": true``. Objects are named as
    :func:`gen2sm.data.synthetic.load_mesh` takes them; ``:`` and ``/`` become ``_`` in folder names.

    Returns:
        The object folders, each readable by :func:`read_folder`.
    """
    from PIL import Image
    from tqdm.auto import tqdm

    from gen2sm.data.synthetic import Renderer, load_mesh, save_render

    if views < 1:
        raise ValueError(f"views must be >= 1, got {views}")
    out = []
    for i, name in enumerate(tqdm(list(objects), desc="render", disable=not progress)):
        folder = Path(root) / Path(str(name)).stem.replace(":", "_").replace("/", "_")
        (folder / "images").mkdir(parents=True, exist_ok=True)
        (folder / "masks").mkdir(exist_ok=True)
        rng = np.random.default_rng(seed * 1_000_003 + i)
        frames = []
        with Renderer(load_mesh(name), size=size) as renderer:
            for v in range(views):
                el, az = float(rng.uniform(*elevation)), float(rng.uniform(0.0, 360.0))
                r = renderer.render(el, az)
                save_render(r, folder / "images" / f"{v:03d}.png")
                Image.fromarray(mask_to_uint8(r.mask)).save(folder / "masks" / f"{v:03d}.png")
                frames.append({"image": f"images/{v:03d}.png", "mask": f"masks/{v:03d}.png", "pose": r.pose.tolist(),
                               "K": np.asarray(r.K).tolist()})
        (folder / "poses.json").write_text(json.dumps({"object": str(name), "z_up": True, "reference": 0, "frames": frames}, indent=1))
        out.append(folder)
    return out
