"""``generator=files``: intermediate views made by any other tool, read from a folder.

A multi-view model gen2sm does not run natively (SyncDreamer, Wonder3D, MVDiffusion++, a renderer)
writes its views and their viewpoints into a folder; ``generator=files generator.path=DIR`` reads it::

    DIR/views.json   {"views": [{"image": "000.png", "elevation": 20.0, "azimuth": 30.0}, ...],
                      "fov": 30.0,          (optional: the views' field of view, degrees)
                      "framed": false}      (optional: true if already framed as gen2sm's scorer frames a query)
    DIR/000.png ...  RGBA (the alpha is the object mask) or RGB on a white background, all one size

**Conventions** (those of :class:`gen2sm.PoseEstimate`; :mod:`gen2sm.generators.base`): ``elevation`` is
the view camera's **absolute** elevation and ``azimuth`` its azimuth **relative to the reference
camera's**, counter-clockwise seen from +z, both in **degrees**; the cameras look at the object's
centre. The declared viewpoints are what the scorer uses — the test-only oracle scorer included
(:func:`gen2sm.generators.base.declared_meta`): nothing is read from the images' own metadata.

Unless ``framed`` is true, each view is matted, composited on white and framed like a query
(:func:`gen2sm.generators.base.frame_views`, with the pinhole camera of ``fov``; without one, the
camera :func:`gen2sm.images.load_view` assumes, ``f = sqrt(w² + h²)``), its viewpoint turned by the
framing's look-at rotation. A folder written by :func:`write_views` (e.g. ``ReferenceState.export_views``)
is ``framed``: its views are used as they are (resized only if the scorer's size differs), so a
reference state exported and read back gives the same estimate.

Bad folders get one-line :class:`ValueError` messages: no folder, no or invalid ``views.json``, wrong
keys, no views, a missing or unreadable image, images of different sizes, an elevation outside [−90, 90].
"""

from __future__ import annotations

import hashlib
import io
import json
import math
import os
from pathlib import Path
from typing import Any

import numpy as np
import torch

from gen2sm._checks import check_elevation
from gen2sm.generators.base import (
    Generator,
    GeneratorOutput,
    declared_meta,
    frame_views,
)
from gen2sm.pixels import GENERATED_BACKGROUND_TOLERANCE, to_float, to_uint8

__all__ = ["VIEW_KEYS", "FilesGenerator", "read_views", "write_views"]

#: the keys of one entry of views.json
VIEW_KEYS = ("image", "elevation", "azimuth")
_TOP_KEYS = ("views", "fov", "framed", "license", "source")


def _number(entry: dict, key: str, where: str) -> float:
    value = entry[key]
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(float(value)):
        raise ValueError(f"{where}: '{key}' must be a finite number of degrees, got {value!r}")
    return float(value)


def read_views(path: str | os.PathLike) -> dict[str, Any]:
    """Read and check a views folder (module docstring): ``{"images", "alpha", "elevation", "azimuth", "fov", "framed", ...}``.

    Returns:
        ``images`` ``(N, 3, H, W)`` float32 in [0, 1]; ``alpha`` ``(N, H, W)`` float32 or ``None`` (RGB
        files); ``elevation``, ``azimuth`` ``(N,)`` float64 degrees; ``fov`` (float or ``None``);
        ``framed`` (bool); ``license`` and ``source`` (strings or ``None``); ``digest``: the first 16 hex
        digits of the SHA-256 of ``views.json`` and every image file it lists, in order.

    Raises:
        ValueError: one line naming what is wrong with the folder and what to do.
    """
    from PIL import Image, UnidentifiedImageError

    folder = Path(os.path.expanduser(str(path)))
    if not folder.is_dir():
        raise ValueError(f"generator.path '{folder}' is not a folder; give a folder holding views.json and the view images")
    jpath = folder / "views.json"
    if not jpath.is_file():
        raise ValueError(f"'{folder}' has no views.json; write {{\"views\": [{{\"image\": \"000.png\", \"elevation\": 20.0, \"azimuth\": 30.0}}, ...]}} there")
    raw = jpath.read_bytes()
    digest = hashlib.sha256(raw)
    try:
        doc = json.loads(raw.decode())
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise ValueError(f"'{jpath}' is not valid JSON: {exc}") from exc
    if not isinstance(doc, dict) or "views" not in doc:
        raise ValueError(f"'{jpath}' must be an object with a 'views' list, got {type(doc).__name__} with keys {sorted(doc) if isinstance(doc, dict) else []}")
    unknown = sorted(set(doc) - set(_TOP_KEYS))
    if unknown:
        raise ValueError(f"'{jpath}' has unknown keys {unknown}; allowed: {list(_TOP_KEYS)}")
    views = doc["views"]
    if not isinstance(views, list) or not views:
        raise ValueError(f"'{jpath}' lists no views: 'views' must be a non-empty list of {{image, elevation, azimuth}}")
    images, alphas, el, az, size = [], [], [], [], None
    any_alpha = False
    for i, entry in enumerate(views):
        where = f"'{jpath}' view {i}"
        if not isinstance(entry, dict) or set(entry) != set(VIEW_KEYS):
            keys = sorted(entry) if isinstance(entry, dict) else type(entry).__name__
            raise ValueError(f"{where} must have exactly the keys {list(VIEW_KEYS)} (degrees), got {keys}")
        e, a = _number(entry, "elevation", where), _number(entry, "azimuth", where)
        try:
            check_elevation(e, f"{where} elevation")
        except ValueError as exc:
            raise ValueError(f"{exc} (absolute elevation in degrees)") from exc
        ipath = folder / str(entry["image"])
        if not ipath.is_file():
            raise ValueError(f"{where}: image file '{ipath}' does not exist")
        try:
            data = ipath.read_bytes()
            digest.update(data)
            with Image.open(io.BytesIO(data)) as im:
                im.load()
                has_alpha = im.mode in ("RGBA", "LA") or (im.mode == "P" and "transparency" in im.info)
                arr = np.asarray(im.convert("RGBA" if has_alpha else "RGB"))
        except (UnidentifiedImageError, OSError) as exc:
            raise ValueError(f"{where}: cannot read image '{ipath}': {exc}") from exc
        if size is None:
            size = arr.shape[:2]
        elif arr.shape[:2] != size:
            raise ValueError(f"{where}: image '{ipath.name}' is {arr.shape[1]}x{arr.shape[0]} but the first view is {size[1]}x{size[0]}; give views of one size")
        any_alpha |= has_alpha
        images.append(arr[..., :3])
        alphas.append(arr[..., 3] if has_alpha else np.full(arr.shape[:2], 255, np.uint8))
        el.append(e)
        az.append(a)
    fov = doc.get("fov")
    if fov is not None and (isinstance(fov, bool) or not isinstance(fov, (int, float)) or not 0.0 < float(fov) < 180.0):
        raise ValueError(f"'{jpath}': 'fov' must be a field of view in degrees in (0, 180), got {fov!r}")
    framed = doc.get("framed", False)
    if not isinstance(framed, bool):
        raise ValueError(f"'{jpath}': 'framed' must be true or false, got {framed!r}")
    x = torch.from_numpy(to_float(np.stack(images).transpose(0, 3, 1, 2)))
    alpha = torch.from_numpy(to_float(np.stack(alphas))) if any_alpha else None
    return {
        "images": x, "alpha": alpha, "elevation": torch.tensor(el, dtype=torch.float64),
        "azimuth": torch.tensor(az, dtype=torch.float64), "fov": None if fov is None else float(fov), "framed": framed,
        "license": doc.get("license"), "source": doc.get("source"), "digest": digest.hexdigest()[:16],
    }


def write_views(
    folder: str | os.PathLike,
    images: torch.Tensor,
    elevation: Any,
    azimuth: Any,
    *,
    framed: bool = True,
    fov: float | None = None,
    license: str | None = None,
    source: str | None = None,
) -> Path:
    """Write views and their viewpoints in the format of :class:`FilesGenerator` (module docstring).

    Args:
        folder: the folder to write (created).
        images: ``(N, 3, H, W)`` uint8, or float in [0, 1] (rounded to 8 bits), on white.
        elevation: ``(N,)`` absolute elevations, degrees.
        azimuth: ``(N,)`` azimuths relative to the reference, degrees.
        framed: whether the images are already framed as gen2sm's scorer frames a query.
        fov: their field of view, degrees, if known.
        license: the licence of what made them, recorded for results.
        source: what made them (free text).

    Returns:
        The folder.
    """
    from PIL import Image

    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    imgs = images if images.dtype == torch.uint8 else to_uint8(images.float())
    el = torch.as_tensor(elevation, dtype=torch.float64).reshape(-1).tolist()
    az = torch.as_tensor(azimuth, dtype=torch.float64).reshape(-1).tolist()
    if imgs.ndim != 4 or imgs.shape[1] != 3 or not (imgs.shape[0] == len(el) == len(az)):
        raise ValueError(f"write_views needs (N, 3, H, W) images and N viewpoints, got {tuple(imgs.shape)}, {len(el)}, {len(az)}")
    entries = []
    for i in range(imgs.shape[0]):
        name = f"{i:03d}.png"
        Image.fromarray(imgs[i].permute(1, 2, 0).cpu().numpy()).save(folder / name, format="PNG")
        entries.append({"image": name, "elevation": float(el[i]), "azimuth": float(az[i])})
    doc: dict[str, Any] = {"views": entries, "framed": bool(framed)}
    if fov is not None:
        doc["fov"] = float(fov)
    if license is not None:
        doc["license"] = str(license)
    if source is not None:
        doc["source"] = str(source)
    tmp = folder / ".views.json.tmp"
    tmp.write_text(json.dumps(doc, indent=1))
    os.replace(tmp, folder / "views.json")
    return folder


class FilesGenerator(Generator):
    """Intermediate views read from a folder (module docstring for the format and conventions).

    Args:
        path: the folder holding ``views.json`` and the images.
        fov: the views' field of view in degrees, when ``views.json`` gives none (``None``: the
            camera :func:`gen2sm.images.load_view` assumes for an image without intrinsics).
        tolerance: matting tolerance for RGB views on white (8-bit levels; :func:`gen2sm.generators.base.matte`,
            :data:`gen2sm.pixels.GENERATED_BACKGROUND_TOLERANCE` by default).
    """

    def __init__(self, path: str | os.PathLike, fov: float | None = None,
                 tolerance: float = GENERATED_BACKGROUND_TOLERANCE) -> None:
        self.path = Path(os.path.expanduser(str(path)))
        if fov is not None and not 0.0 < float(fov) < 180.0:
            raise ValueError(f"fov must be in (0, 180) degrees, got {fov}")
        self.fov = None if fov is None else float(fov)
        self.tolerance = float(tolerance)
        self._read: dict[str, Any] | None = None

    def _views(self) -> dict[str, Any]:
        if self._read is None:
            self._read = read_views(self.path)
        return self._read

    @property
    def license(self) -> str:  # type: ignore[override]
        return str(self._views().get("license") or "unknown (views read from files: see what made them)")

    def digest(self) -> str:
        """SHA-256 (16 hex digits) of ``views.json`` and every image file it lists, as read (a changed folder is
        another generator); computed once, from the bytes :func:`read_views` reads."""
        return str(self._views()["digest"])

    def identity(self) -> dict[str, Any]:
        return {**super().identity(), "path": str(self.path.resolve()), "digest": self.digest(), "fov": self.fov,
                "tolerance": self.tolerance}

    def generate(self, backbone: Any, view: Any, elevation: float, progress: bool = False) -> GeneratorOutput:
        """The folder's views, framed for ``backbone`` (module docstring); ``elevation`` is the reference's."""
        import torch.nn.functional as F

        check_elevation(elevation, "reference elevation")
        v = self._views()
        size = int(backbone.capabilities.image_size)
        if v["framed"]:
            images, el, az = v["images"], v["elevation"], v["azimuth"]
            if v["alpha"] is not None:  # on white
                images = images * v["alpha"][:, None] + (1.0 - v["alpha"][:, None])
            if images.shape[-1] != size or images.shape[-2] != size:
                images = F.interpolate(images, size=(size, size), mode="bicubic", antialias=True, align_corners=False).clamp(0, 1)
        else:
            h, w = v["images"].shape[-2:]
            fov = v["fov"] if v["fov"] is not None else self.fov
            if fov is None:  # load_view's default camera: f = sqrt(w² + h²)
                fov = math.degrees(2.0 * math.atan((w / 2.0) / math.hypot(w, h)))
            images, el, az = frame_views(v["images"], v["elevation"], v["azimuth"], fov=fov, size=size, background=255.0,
                                         alpha=v["alpha"], tolerance=self.tolerance)
        return GeneratorOutput(images.float(), el, az, declared_meta(view, el, az))
