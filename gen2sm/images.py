"""Load an image into a :class:`View`: mask, white background, look-at warp, model-size crops.

:func:`load_view` turns a file, an array, a PIL image or a synthetic render into the two square
images the method uses, prepared as the official Gen2SM code prepares them:

1. the object mask (given, from an alpha channel, or "not white"), thresholded like the official
   loader (``> 125`` for 8-bit masks); the image is composited on white outside it;
2. the tight bounding box of the mask (max indices inclusive);
3. the **look-at warp**: a homography :math:`K_{new} R_{rect} K^{-1}` that turns the camera to look at
   the bbox centre (:func:`gen2sm.geometry.look_at_rotation`) into a square of side
   ``int(max(w, h) * (1 + 2 * margin))`` with a white border;
4. ``View.image`` — the *score input*: the warp resized to ``size`` (LANCZOS); the object fills
   about 1/1.1 of the frame;
5. ``View.generation_image`` — the *generation input* of the official code: the warp shrunk (never
   enlarged) to fit ``220/256 * size`` and pasted in the centre of a white ``size`` square.

The two scales differ (about 91 % and 78 % of the frame) exactly as in the official code; the
two-side score uses the generation input for the reference by default (configurable).

Images are float tensors in [0, 1], channels first, on the CPU; backbones move them explicitly.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import threading
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import torch
from PIL import Image, ImageOps, UnidentifiedImageError

from gen2sm import geometry
from gen2sm._checks import check_elevation, check_finite
from gen2sm.pixels import (
    ALPHA_THRESHOLD,
    FLOAT_MASK_THRESHOLD,
    UINT16_TO_UINT8,
    WHITE_THRESHOLD,
    is_white,
    levels_to_uint8,
    to_float,
)

__all__ = [
    "View", "LookAt", "load_view", "read_image", "look_at_warp", "look_at_warp_and_camera", "look_at_homography", "score_image",
    "generation_thumbnail", "META_KEY", "decode_meta", "read_render_meta", "MODEL_INPUTS", "exif_intrinsics",
    "MIN_IMAGE_SIZE", "MAX_IMAGE_PIXELS_ENV", "max_image_pixels",
]

#: the smallest image side, in pixels, :func:`read_image` accepts (smaller ones hold no pose, and
#: GrabCut cannot seed a background from their border)
MIN_IMAGE_SIZE = 8

#: the environment variable that sets :func:`max_image_pixels` (a guard against decompression bombs)
MAX_IMAGE_PIXELS_ENV = "GEN2SM_MAX_IMAGE_PIXELS"
_DEFAULT_MAX_IMAGE_PIXELS = 89_478_485  # Pillow's own default (Image.MAX_IMAGE_PIXELS)
_PIL_LIMIT_LOCK = threading.Lock()  # Pillow's limit is lifted for one header read at a time


def max_image_pixels() -> int:
    """The largest image (width × height, pixels) an image file may have: :data:`MAX_IMAGE_PIXELS_ENV`
    when set (a positive integer), else 89,478,485 (Pillow's default limit).

    Raises:
        ValueError: the environment variable is set but is not a positive integer.
    """
    text = os.environ.get(MAX_IMAGE_PIXELS_ENV, "").strip()
    if not text:
        return _DEFAULT_MAX_IMAGE_PIXELS
    if not text.isdigit() or int(text) < 1:
        raise ValueError(f"{MAX_IMAGE_PIXELS_ENV} must be a positive integer (pixels), got {text!r}")
    return int(text)


def _open_image(path: Path, what: str = "image") -> Image.Image:
    """``Image.open(path)`` with its size checked against :func:`max_image_pixels` before any pixel is decoded.

    Pillow's own decompression-bomb check is replaced by this one (so the limit and the setting
    that raises it are named, and a raised limit is honoured); the caller closes the image.

    Raises:
        ValueError: the file cannot be read as an image, or it has more pixels than the limit.
    """
    import warnings

    limit = max_image_pixels()
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", Image.DecompressionBombWarning)
            try:
                img = Image.open(path)
            except Image.DecompressionBombError:  # over twice Pillow's limit: read the header without its check
                with _PIL_LIMIT_LOCK:
                    saved, Image.MAX_IMAGE_PIXELS = Image.MAX_IMAGE_PIXELS, None
                    try:
                        img = Image.open(path)
                    finally:
                        Image.MAX_IMAGE_PIXELS = saved
    except (UnidentifiedImageError, OSError, SyntaxError) as exc:
        raise ValueError(f"cannot read {what} '{path}' ({exc}); pass a PNG, JPEG or similar file") from exc
    if img.width * img.height > limit:
        img.close()
        raise ValueError(
            f"{what} '{path}' is {img.width}x{img.height} = {img.width * img.height:,} pixels, more than the limit of "
            f"{limit:,} (a guard against decompression bombs); shrink it, or raise the limit with the environment "
            f"variable {MAX_IMAGE_PIXELS_ENV}=PIXELS"
        )
    return img


def _pil_to_array(img: Image.Image) -> tuple[np.ndarray, np.ndarray | None]:
    """``(rgb uint8 (H, W, 3), alpha uint8 (H, W) or None)`` of a PIL image; 16- and 32-bit single-channel
    images (modes ``I;16*``, ``I``, ``F``) are scaled to 8 bits from their full range (65535 for
    16-bit data), not clipped."""
    if img.mode in ("RGBA", "LA", "PA") or (img.mode == "P" and "transparency" in img.info):
        rgba = np.asarray(img.convert("RGBA"))
        return np.ascontiguousarray(rgba[..., :3]), np.ascontiguousarray(rgba[..., 3])
    if img.mode.startswith("I;16") or img.mode == "I":
        a = np.asarray(img).astype(np.float64)
        scale = UINT16_TO_UINT8 if img.mode.startswith("I;16") or a.max(initial=0) > 255 else 1.0
        grey = levels_to_uint8(a, scale)
        return np.ascontiguousarray(np.repeat(grey[..., None], 3, axis=-1)), None
    if img.mode == "F":
        a = np.asarray(img).astype(np.float64)
        check_finite(a, "image")
        grey = levels_to_uint8(a, 255.0 if a.max(initial=0) <= 1.0 else 1.0)
        return np.ascontiguousarray(np.repeat(grey[..., None], 3, axis=-1)), None
    return np.ascontiguousarray(np.asarray(img.convert("RGB"))), None


def _check_image_size(width: int, height: int, name: str) -> None:
    """Refuse an image smaller than :data:`MIN_IMAGE_SIZE` on a side."""
    if min(width, height) < MIN_IMAGE_SIZE:
        raise ValueError(
            f"image{' ' + name if name else ''} is {width}x{height} pixels: too small (at least {MIN_IMAGE_SIZE}x{MIN_IMAGE_SIZE} are needed); "
            "pass a larger image of the object"
        )

#: the two framings of a prepared view fed to a model: ``"generation"`` (:attr:`View.generation_image`,
#: the official 220-px generation input) or ``"score"`` (:attr:`View.image`, the score input); :meth:`View.model_input`
MODEL_INPUTS = ("generation", "score")

#: Name of the PNG text chunk that carries a synthetic render's metadata (true viewpoint, K, pose);
#: :func:`gen2sm.data.synthetic.save_render` writes it, :func:`read_render_meta` and :func:`read_image` read it.
META_KEY = "gen2sm"


def decode_meta(text: Mapping[str, str], where: str = "the image") -> dict | None:
    """The decoded :data:`META_KEY` chunk among a PNG's text chunks, or ``None`` if there is none.

    Raises:
        ValueError: the chunk is not valid JSON (``where`` names the file in the message).
    """
    if META_KEY not in text:
        return None
    try:
        return json.loads(text[META_KEY])
    except json.JSONDecodeError as exc:
        raise ValueError(f"'{where}' has a corrupt '{META_KEY}' metadata chunk (not valid JSON: {exc})") from exc


def read_render_meta(path: str | os.PathLike) -> dict | None:
    """The metadata :func:`gen2sm.data.synthetic.save_render` wrote into a PNG, without decoding its pixels.

    Returns:
        The decoded JSON of the ``"gen2sm"`` text chunk (see :attr:`gen2sm.data.synthetic.Render.meta`),
        or ``None`` if the image has no such chunk.

    Raises:
        ValueError: the file is missing or not a readable image, or the chunk is not valid JSON.
    """
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"image file '{path}' does not exist or is not a file")
    with _open_image(path) as image:
        try:
            image.load()
        except (OSError, SyntaxError, ValueError) as exc:
            raise ValueError(f"cannot read '{path}' as an image ({exc})") from exc
        text = dict(getattr(image, "text", {}) or {})
    return decode_meta(text, str(path))

#: Official generation input: longest side 220 px on a 256 px canvas (``thumbnail([220, 220])``).
_GENERATION_FRACTION = 220.0 / 256.0


@dataclasses.dataclass
class View:
    """One image of the object, prepared for the method.

    Attributes:
        image: score input, ``(3, size, size)`` float32 in [0, 1], object on white (module docstring).
        generation_image: generation input, ``(3, size, size)`` float32 in [0, 1] (module docstring).
        mask: ``(size, size)`` bool, the warped object mask at ``image`` resolution.
        K: ``(3, 3)`` float64 intrinsics of the *original* image (of the rolled canvas when ``roll`` is not 0).
        rect: ``(3, 3)`` float64 look-at rotation, ``x_warp = rect @ R_z(roll) @ x_orig``
            (:func:`gen2sm.geometry.camera_rotation`).
        bbox: ``(x1, y1, x2, y2)`` tight mask box in the original image (or rolled canvas), max indices inclusive.
        elevation: camera elevation in degrees if known (required for the reference), else ``None``.
        meta: JSON-serialisable metadata. When the source carries its true camera pose
            (``meta["pose"]``, a world-to-camera matrix in the object frame — synthetic renders and
            ground-truth datasets), :func:`load_view` adds ``meta["looked_at_viewpoint"]``: the
            viewpoint of the *looked-at* camera (``rect @ R``), which is what the method estimates
            and what a ground-truth reference elevation should be taken from.
        name: a label for messages and reports (the file name when loaded from a file).
        image_K: ``(3, 3)`` float64 intrinsics of the looked-at camera in ``image``'s pixels, or
            ``None`` when unknown (it is not saved with a reference state: a restored view has none).
        roll: in-plane roll in degrees applied before the look-at (``load_view(roll=...)``): the
            view is prepared as if its camera were turned about its optical axis,
            ``x_new = R_z(roll) x_orig`` (camera x right, y down: the content turns by ``roll``
            clockwise on the screen). 0 for an image as taken.
        original: what :meth:`rolled` needs to prepare the image again: the original RGB, mask, K and
            the preparation settings (kept in memory only, never saved; ``None`` for a restored view).
    """

    image: torch.Tensor
    generation_image: torch.Tensor
    mask: torch.Tensor
    K: torch.Tensor
    rect: torch.Tensor
    bbox: tuple[int, int, int, int]
    elevation: float | None = None
    meta: dict = dataclasses.field(default_factory=dict)
    name: str = "view"
    image_K: torch.Tensor | None = None
    roll: float = 0.0
    original: dict | None = dataclasses.field(default=None, repr=False, compare=False)

    @property
    def size(self) -> int:
        """Side of the square model-size images in pixels."""
        return int(self.image.shape[-1])

    def model_input(self, framing: str) -> torch.Tensor:
        """The image fed to a model in one of :data:`MODEL_INPUTS`: ``generation_image`` or ``image``, ``(3, size, size)``.

        Raises:
            ValueError: another framing.
        """
        if framing not in MODEL_INPUTS:
            raise ValueError(f"the framing must be one of {MODEL_INPUTS}, got {framing!r}")
        return self.generation_image if framing == "generation" else self.image

    def with_elevation(self, elevation: float | None) -> View:
        """A copy of this view with another known elevation (degrees, within [-90, 90])."""
        if elevation is not None:
            check_elevation(elevation, "elevation")
            elevation = float(elevation)
        return dataclasses.replace(self, elevation=elevation)

    def rolled(self, roll: float) -> View:
        """This image prepared again with another in-plane ``roll`` (degrees; ``load_view(roll=...)``).

        The roll turns the *original* image about its principal point before the look-at warp, so
        the object is framed again in the turned camera (a turn of the prepared square would crop
        its corners and keep the old framing). The elevation, name and metadata are kept.

        Raises:
            ValueError: the view has no original image (one restored from a saved state).
        """
        if self.original is None:
            raise ValueError(f"view {self.name!r} keeps no original image (restored from a state?); load it again with load_view to roll it")
        o = self.original
        meta = {k: v for k, v in self.meta.items() if k != "looked_at_viewpoint"}
        return load_view(o["image"], mask=o["mask"], K=o["K"], elevation=self.elevation, meta=meta, name=self.name,
                         roll=float(roll), **o["settings"])

    # -- (de)serialisation: plain tensors + JSON, used by ReferenceState ---------------------------
    def state_tensors(self, prefix: str) -> dict[str, torch.Tensor]:
        """The tensors of this view, keyed ``prefix + field``, for a safetensors file."""
        return {
            prefix + "image": self.image.contiguous(),
            prefix + "generation_image": self.generation_image.contiguous(),
            prefix + "mask": self.mask.to(torch.uint8).contiguous(),
            prefix + "K": self.K.contiguous(),
            prefix + "rect": self.rect.contiguous(),
        }

    def state_info(self) -> dict:
        """The JSON-serialisable fields of this view."""
        info = {"bbox": list(self.bbox), "elevation": self.elevation, "meta": self.meta, "name": self.name}
        if self.roll:
            info["roll"] = self.roll
        return info

    @classmethod
    def from_state(cls, tensors: Mapping[str, torch.Tensor], info: Mapping[str, Any], prefix: str) -> View:
        """Inverse of :meth:`state_tensors` and :meth:`state_info`."""
        return cls(
            image=tensors[prefix + "image"].float(),
            generation_image=tensors[prefix + "generation_image"].float(),
            mask=tensors[prefix + "mask"].bool(),
            K=tensors[prefix + "K"].double(),
            rect=tensors[prefix + "rect"].double(),
            bbox=tuple(int(v) for v in info["bbox"]),  # type: ignore[arg-type]
            elevation=None if info.get("elevation") is None else float(info["elevation"]),
            meta=dict(info.get("meta") or {}),
            name=str(info.get("name", "view")),
            roll=float(info.get("roll", 0.0)),
        )


def read_image(source: Any) -> tuple[np.ndarray, np.ndarray | None, dict, str]:
    """Read an image source into ``(rgb uint8 (H, W, 3), alpha uint8 (H, W) or None, meta, name)``.

    Accepts a path, a PIL image, a numpy array ``(H, W)``, ``(H, W, 3)`` or ``(H, W, 4)`` (uint8, or
    float in [0, 1]), or a tensor ``(3|4, H, W)`` / ``(H, W)`` float in [0, 1]. A PNG written by
    :func:`gen2sm.data.synthetic.save_render` also yields its metadata. A file's EXIF orientation
    is applied (the image as a viewer shows it, as E2VG reads NAVI's photos), and a photo's EXIF
    35 mm-equivalent focal length, where present, gives ``meta["K"]`` (:func:`exif_intrinsics`).
    16-bit images (arrays, and PNGs of any mode, single-channel ``I;16`` included) are scaled to 8 bits.

    Raises:
        ValueError: a missing or unreadable file, a file of more than :func:`max_image_pixels`
            pixels (checked before decoding), an empty array, an unsupported array shape or
            dtype, NaN/inf, or float values outside [0, 1]. (:func:`load_view` also refuses an
            image smaller than :data:`MIN_IMAGE_SIZE` on a side.)
    """
    meta: dict = {}
    name = "image"
    if isinstance(source, (str, os.PathLike)):
        path = Path(source)
        name = path.name
        if not path.is_file():
            raise ValueError(f"image file '{path}' does not exist or is not a file")
        with _open_image(path) as img:
            try:
                img.load()
                text = getattr(img, "text", {}) or {}
                # as a viewer shows it: a photo's EXIF orientation applied (NAVI's JPEGs carry one; E2VG transposes them too)
                pil = ImageOps.exif_transpose(img)
            except (OSError, SyntaxError, ValueError) as exc:
                raise ValueError(f"cannot read '{path}' as an image ({exc}); pass a PNG, JPEG or similar file") from exc
        meta = decode_meta(text, str(path)) or {}
        if "K" not in meta:
            K_exif = exif_intrinsics(img, pil.width, pil.height)
            if K_exif is not None:
                meta = {**meta, "K": K_exif.tolist(), "K_from": "exif"}
        source = pil
    if isinstance(source, Image.Image):
        return (*_pil_to_array(source), meta, name)
    if isinstance(source, torch.Tensor):
        t = source.detach().cpu()
        if t.ndim == 3 and t.shape[0] in (1, 3, 4):
            t = t.permute(1, 2, 0)
        source = t.numpy()
    if isinstance(source, np.ndarray):
        arr = source
        if arr.ndim == 3 and arr.shape[-1] == 1:
            arr = arr[..., 0]
        if arr.ndim == 2:
            arr = np.repeat(arr[..., None], 3, axis=-1)
        if arr.ndim != 3 or arr.shape[-1] not in (3, 4):
            raise ValueError(f"image array must have shape (H, W), (H, W, 3) or (H, W, 4), got {arr.shape}")
        if arr.shape[0] < 1 or arr.shape[1] < 1:
            raise ValueError(f"image is empty: {arr.shape[1]}x{arr.shape[0]} pixels")
        if arr.dtype == np.uint8:
            u8 = arr
        elif arr.dtype == np.uint16:  # 16-bit images: scale to 8 bits
            u8 = levels_to_uint8(arr.astype(np.float64), UINT16_TO_UINT8)
        elif arr.dtype.kind in "fc" or arr.dtype.kind in "iub":
            f = arr.astype(np.float64)
            check_finite(f, "image")
            if arr.dtype.kind == "f" and (f.min() < -1e-6 or f.max() > 1.0 + 1e-6):
                raise ValueError(
                    f"float image values must lie in [0, 1], got [{f.min():.3g}, {f.max():.3g}]; "
                    "pass uint8 for 0..255 images"
                )
            scale = 255.0 if arr.dtype.kind == "f" else 1.0
            u8 = levels_to_uint8(f, scale)
        else:
            raise ValueError(f"unsupported image dtype {arr.dtype}")
        alpha = np.ascontiguousarray(u8[..., 3]) if u8.shape[-1] == 4 else None
        return np.ascontiguousarray(u8[..., :3]), alpha, meta, name
    raise ValueError(
        f"cannot load an image from {type(source).__name__}; pass a file path, a numpy array, "
        "a torch tensor or a PIL image"
    )


def _read_mask(mask: Any, shape: tuple[int, int]) -> np.ndarray:
    """``(H, W)`` bool object mask from a file, PIL image, tensor or array (:func:`load_view`'s ``mask``;
    the first channel of an ``(H, W, C)`` one).

    Bool is used as it is, float thresholded at :data:`~gen2sm.pixels.FLOAT_MASK_THRESHOLD`, 0/1 integers
    at 0, other integers (8-bit) at :data:`~gen2sm.pixels.ALPHA_THRESHOLD`.

    Raises:
        ValueError: an unreadable file, not 2-D, another size than the image's ``shape``, or NaN/inf.
    """
    if isinstance(mask, (str, os.PathLike)):
        path = Path(mask)
        if not path.is_file():
            raise ValueError(f"mask file '{path}' does not exist or is not a file")
        with _open_image(path, "mask") as img:
            try:
                img.load()
                img = ImageOps.exif_transpose(img)
                arr = _pil_to_array(img)[0][..., 0] if img.mode.startswith("I") or img.mode == "F" else np.asarray(img.convert("L"))
            except (OSError, SyntaxError, ValueError) as exc:
                raise ValueError(f"cannot read mask '{path}' as an image ({exc})") from exc
    elif isinstance(mask, Image.Image):
        arr = np.asarray(mask.convert("L"))
    elif isinstance(mask, torch.Tensor):
        arr = mask.detach().cpu().numpy()
    else:
        arr = np.asarray(mask)
    if arr.ndim == 3 and arr.shape[-1] in (1, 3, 4):
        arr = arr[..., 0]
    if arr.ndim != 2:
        raise ValueError(f"mask must be a 2-D (H, W) array, got shape {arr.shape}")
    if arr.shape != shape:
        raise ValueError(
            f"mask is {arr.shape[1]}x{arr.shape[0]} (WxH) but the image is {shape[1]}x{shape[0]}; "
            "pass a mask of the image's size"
        )
    if arr.dtype == bool:
        return arr
    if arr.dtype.kind == "f":
        check_finite(arr, "mask")
        return arr > FLOAT_MASK_THRESHOLD
    if arr.size and int(arr.max()) <= 1:  # a 0/1 integer mask
        return arr > 0
    return arr > ALPHA_THRESHOLD


def generation_thumbnail(warp: np.ndarray, size: int) -> np.ndarray:
    """Official generation input: shrink (never enlarge) to fit ``220/256 * size`` and centre on white.

    Args:
        warp: ``(S, S, 3)`` uint8 look-at warp.
        size: canvas side in pixels.

    Returns:
        ``(size, size, 3)`` uint8.
    """
    img = Image.fromarray(warp)
    side = max(1, int(round(_GENERATION_FRACTION * size)))
    img.thumbnail((side, side), Image.Resampling.LANCZOS)
    canvas = Image.new("RGB", (size, size), (255, 255, 255))
    canvas.paste(img, ((size - img.width) // 2, (size - img.height) // 2))
    return np.asarray(canvas)


#: the diagonal of a 36 x 24 mm frame, in mm: a 35 mm-equivalent focal length f35 is f35 / this of the image diagonal
FULL_FRAME_DIAGONAL_MM = float(np.hypot(36.0, 24.0))


def exif_intrinsics(image: Image.Image, width: int, height: int) -> np.ndarray | None:
    """``(3, 3)`` intrinsics from a photo's EXIF ``FocalLengthIn35mmFilm``, or ``None`` without one.

    ``f = f35 / 43.27 mm × sqrt(w² + h²)`` pixels (a 35 mm-equivalent focal length is defined on the
    36 × 24 mm frame's diagonal), principal point at the centre. ``width`` and ``height`` are the
    image's as shown (after its EXIF orientation). The default without EXIF, :func:`_default_K`, is
    the same rule at f35 = 43.27 mm (a "normal" lens).

    Example:
        >>> img = Image.new("RGB", (40, 30))
        >>> img.getexif().get_ifd(0x8769)[0xA405] = 28
        >>> round(float(exif_intrinsics(img, 40, 30)[0, 0]), 3)  # 28 / 43.27 * 50
        32.358
    """
    try:
        f35 = image.getexif().get_ifd(0x8769).get(0xA405)
    except Exception:  # unreadable EXIF: as if there were none
        return None
    try:
        f35 = float(f35)
    except (TypeError, ValueError):
        return None
    if not (math.isfinite(f35) and f35 > 0):
        return None
    K = _default_K(width, height)  # f = the diagonal: f35 = 43.27 mm
    K[0, 0] = K[1, 1] = K[0, 0] * f35 / FULL_FRAME_DIAGONAL_MM
    return K


def _default_K(width: int, height: int) -> np.ndarray:
    """``(3, 3)`` intrinsics assumed for an image without any: ``f = sqrt(w² + h²)``, principal point at the centre."""
    f = float(np.hypot(width, height))
    return np.array([[f, 0.0, width / 2.0], [0.0, f, height / 2.0], [0.0, 0.0, 1.0]])


def look_at_homography(
    mask: np.ndarray, K: np.ndarray, margin: float = 0.05, exact: bool = False
) -> tuple[np.ndarray, np.ndarray, torch.Tensor, tuple[int, int, int, int], int]:
    """The geometry of the look-at warp: ``(H, K_new, rect, bbox, side)``.

    ``H = K_new rect K⁻¹`` maps original pixels to the ``side × side`` warp (OpenCV pixel
    coordinates, centres at integers); ``K_new`` are the looked-at camera's intrinsics in the warp and
    ``rect`` its rotation (``x_warp = rect @ x_orig`` in camera coordinates).
    """
    ys, xs = np.nonzero(mask)
    bbox = (int(xs.min()), int(ys.min()), int(xs.max()), int(ys.max()))
    rect = geometry.look_at_rotation(bbox, K, exact=exact)
    s_obj = max(bbox[2] - bbox[0], bbox[3] - bbox[1]) * (1.0 + 2.0 * margin)
    side = max(int(s_obj), 2)
    s_obj = max(s_obj, 1e-6)
    centre = np.array([(bbox[0] + bbox[2]) / 2.0 - K[0, 2], (bbox[1] + bbox[3]) / 2.0 - K[1, 2]])
    f_raw = 0.5 * (K[0, 0] + K[1, 1])
    f_new = float(np.sqrt(centre @ centre + f_raw * f_raw)) * (side / s_obj)
    K_new = np.array([[f_new, 0.0, side / 2.0], [0.0, f_new, side / 2.0], [0.0, 0.0, 1.0]])
    H = K_new @ rect.numpy() @ np.linalg.inv(K)
    return H, K_new, rect, bbox, side


@dataclasses.dataclass(frozen=True, eq=False)
class LookAt:
    """The look-at warp of one image and the cameras it involves (:func:`look_at_warp_and_camera`).

    Attributes:
        warp: ``(S, S, 3)`` uint8, the image composited on white and warped (bilinear, white outside),
            ``S = int(max(w, h) * (1 + 2 margin))`` for the mask's bbox of ``w × h``.
        warp_mask: ``(S, S)`` uint8, the mask warped the same way (nearest; 1 on the object, 0 outside).
        rect: ``(3, 3)`` float64 tensor, the look-at rotation, ``x_warp = rect @ x`` in the coordinates of
            the camera the look-at starts from (:func:`gen2sm.geometry.look_at_rotation`).
        bbox: ``(x1, y1, x2, y2)`` the tight mask box in that camera's image, max indices inclusive.
        K: ``(3, 3)`` float64 intrinsics of the looked-at camera, in pixels of the warp resized to
            ``size`` (``S`` when no size is given).
        K_source: ``(3, 3)`` float64 intrinsics of the camera the look-at starts from: the given ``K``,
            or with a roll the turned camera's, on the canvas that holds the whole turned image.
    """

    warp: np.ndarray
    warp_mask: np.ndarray
    rect: torch.Tensor
    bbox: tuple[int, int, int, int]
    K: np.ndarray
    K_source: np.ndarray


def look_at_warp(rgb: np.ndarray, mask: np.ndarray, K: np.ndarray, margin: float = 0.05, exact: bool = False) -> LookAt:
    """Composite on white and warp the camera to look at the mask's bbox centre (:func:`look_at_homography`).

    Args:
        rgb: ``(H, W, 3)`` uint8.
        mask: ``(H, W)`` bool, not empty.
        K: ``(3, 3)`` float64 intrinsics.
        margin: bbox margin on each side.
        exact: exact look-at rotation instead of the official approximation.

    Returns:
        The :class:`LookAt`, its ``K`` in the warp's own pixels.
    """
    return look_at_warp_and_camera(rgb, mask, K, margin=margin, exact=exact)


def look_at_warp_and_camera(
    rgb: np.ndarray, mask: np.ndarray, K: np.ndarray, margin: float = 0.05, exact: bool = False, size: int | None = None,
    roll: float = 0.0,
) -> LookAt:
    """:func:`look_at_warp` with the looked-at camera's intrinsics in pixels of the warp resized to ``size``
    (default: the warp's own side ``S``), and an optional in-plane ``roll``.

    With a ``roll`` (degrees) the camera is first turned about its optical axis (:func:`_roll_camera`):
    the look-at frames the object in the turned camera's image (its bbox, ``rect`` and the returned
    bbox are the turned camera's), and the image is resampled once, by the two homographies composed.

    Returns:
        The :class:`LookAt`.

    Raises:
        ValueError: no object is left in the image after the roll.
    """
    return _look_at(rgb, mask, K, margin=margin, exact=exact, size=size, roll=roll)


def _look_at(
    rgb: np.ndarray, mask: np.ndarray, K: np.ndarray, margin: float, exact: bool, size: int | None, roll: float,
    name: str = "the image",
) -> LookAt:
    """:func:`look_at_warp_and_camera`, naming the image ``name`` in its error message."""
    pre, K_geo, mask_geo = _roll_camera(mask, K, roll) if roll else (np.eye(3), K, mask)
    if roll and not mask_geo.any():
        raise ValueError(f"no object left in {name} after a roll of {roll:g} degrees")
    H, K_new, rect, bbox, side = look_at_homography(mask_geo, K_geo, margin=margin, exact=exact)
    warp, warp_mask = _warp_on_white(rgb, mask, H @ pre, side)
    K_out = K_new.copy()
    K_out[:2] *= (side if size is None else size) / side
    return LookAt(warp=warp, warp_mask=warp_mask, rect=rect, bbox=bbox, K=K_out, K_source=K_geo)


def _to_tensor(a: np.ndarray) -> torch.Tensor:
    """``(H, W, 3)`` uint8 → ``(3, H, W)`` float32 in [0, 1] (numpy: much faster than torch here; the
    reciprocal conversion of :func:`gen2sm.pixels.to_float`)."""
    return torch.from_numpy(to_float(np.ascontiguousarray(a.transpose(2, 0, 1), dtype=np.float32), reciprocal=True))


def score_image(warp: np.ndarray, size: int) -> torch.Tensor:
    """Official score input: the look-at warp resized to ``size`` (LANCZOS), ``(3, size, size)`` in [0, 1]."""
    return _to_tensor(np.asarray(Image.fromarray(warp).resize((size, size), Image.Resampling.LANCZOS)))


def _looked_at_viewpoint(pose: Any, rect: torch.Tensor) -> dict[str, float]:
    """``{"elevation", "azimuth"}`` (degrees) of the looked-at camera ``rect @ R`` of a world-to-camera ``pose``.

    Raises:
        ValueError: ``pose`` is not a 3x4 or 4x4 matrix.
    """
    P = torch.as_tensor(np.asarray(pose, dtype=np.float64))
    if P.ndim != 2 or P.shape[0] < 3 or P.shape[1] < 3:
        raise ValueError(f"meta['pose'] must be a 3x4 or 4x4 world-to-camera matrix, got shape {tuple(P.shape)}")
    elevation, azimuth = geometry.rotation_to_viewpoint(rect @ P[:3, :3])
    return {"elevation": float(elevation), "azimuth": float(azimuth)}


def load_view(
    source: Any,
    mask: Any = None,
    K: Any = None,
    elevation: float | None = None,
    *,
    size: int = 256,
    margin: float = 0.05,
    exact_look_at: bool = False,
    white_threshold: int = WHITE_THRESHOLD,
    meta: Mapping[str, Any] | None = None,
    name: str | None = None,
    min_object_size: int = 4,
    roll: float = 0.0,
    masker: Any = None,
) -> View:
    """Load an image of the object as a :class:`View` (mask, white background, look-at warp).

    Args:
        source: image file path, numpy array ``(H, W[, 3|4])`` (uint8 or float in [0, 1]), tensor
            ``(3|4, H, W)`` in [0, 1], PIL image, or a synthetic render (an object with ``image``,
            ``mask``, ``K`` and ``meta`` attributes, such as :class:`gen2sm.data.synthetic.Render`).
        mask: object mask — file path or array ``(H, W)``: bool, 0/1 integers, 8-bit thresholded at
            125 (:data:`~gen2sm.pixels.ALPHA_THRESHOLD`), or float thresholded at 0.5
            (:data:`~gen2sm.pixels.FLOAT_MASK_THRESHOLD`); ``"auto"`` (``masker``'s automatic mask) or a
            :class:`gen2sm.masks.Masker`. Default: the alpha channel if there is one, else, on a white
            background (:func:`gen2sm.masks.plain_background`), the pixels that are not white (some
            channel ``<= white_threshold``, :data:`~gen2sm.pixels.WHITE_THRESHOLD` by default), else
            ``"auto"`` (:func:`gen2sm.masks.automatic_masker`).
            Which one was used is ``View.original["mask_method"]``.
        K: ``(3, 3)`` intrinsics in pixels. Default: the render's K or a PNG's metadata K if present,
            else ``f = sqrt(w^2 + h^2)`` with the principal point at the image centre.
        elevation: elevation of the camera looking at the object, in degrees, if known; within
            [-90, 90]. With a ground-truth pose in ``meta["pose"]``, the exact value for the method is
            ``View.meta["looked_at_viewpoint"]["elevation"]``.
        size: side of the model-size square images (256 for the Zero123 family).
        margin: look-at margin on each side of the bbox (official 0.05).
        exact_look_at: use the exact look-at rotation instead of the official approximation.
        white_threshold: see ``mask``.
        meta: extra metadata merged into ``View.meta``.
        name: label of the view (default: the file name).
        min_object_size: the object's bounding box must be at least this many pixels on its longer
            side (a smaller one holds too little to estimate a pose from).
        roll: in-plane roll in degrees: the image is first turned about its principal point as if
            its camera were turned about the optical axis, ``x_new = R_z(roll) x_orig``, onto a
            canvas large enough to hold all of it (:attr:`View.roll`), and framed by the bbox of the
            turned mask, anti-aliased (:func:`_roll_camera`); 0 (default) leaves it as taken.
        masker: the :class:`gen2sm.masks.Masker` of ``mask="auto"`` (the ``masker`` config group's
            choice; :class:`gen2sm.Gen2SM` passes its own). ``None``: GrabCut with its defaults
            (:class:`gen2sm.masks.GrabCutMasker`, no weights).

    Returns:
        The :class:`View`.

    Raises:
        ValueError: unreadable or non-image file, a file over :func:`max_image_pixels`, an image
            smaller than :data:`MIN_IMAGE_SIZE` pixels on a side (refused before any masker runs),
            NaN/inf values, a mask of the wrong size, an empty mask (no object found), an object smaller than ``min_object_size``, a bad K, or an
            elevation outside [-90, 90]; :class:`gen2sm.masks.MaskRefused` (a ``ValueError``) for an
            automatic mask that would give a meaningless pose (no object, nearly the whole image,
            the border touched on several sides, several similar objects).
    """
    source, mask, K, render_meta = _unpack_render(source, mask, K)
    rgb, alpha, file_meta, default_name = read_image(source)
    label = name or default_name
    _check_image_size(rgb.shape[1], rgb.shape[0], f"'{label}'" if label != "image" else "")  # before any masker
    meta_all = {**file_meta, **render_meta, **(dict(meta) if meta else {})}
    m, mask_method = _object_mask(rgb, alpha, mask, white_threshold, min_object_size, label, masker)
    elevation = _check_view_settings(elevation, size, margin)
    Km = _intrinsics(meta_all["K"] if K is None and "K" in meta_all else K, rgb.shape[1], rgb.shape[0])
    check_finite([roll], "roll")
    roll = float(roll)
    original = {"image": rgb, "mask": m, "K": Km.copy(),
                "mask_method": mask_method,
                "settings": {"size": size, "margin": margin, "exact_look_at": exact_look_at,
                             "white_threshold": white_threshold, "min_object_size": min_object_size}}
    look = _look_at(rgb, m, Km, margin=margin, exact=exact_look_at, size=size, roll=roll, name=label)
    if "pose" in meta_all:
        meta_all["looked_at_viewpoint"] = _looked_at_viewpoint(meta_all["pose"], look.rect @ geometry.rotation_z(roll))
    return _view_of(look, size, elevation=elevation, meta=meta_all, name=label, roll=roll, original=original)


def _view_of(look: LookAt, size: int, **fields: Any) -> View:
    """The :class:`View` of a look-at warp: the score and generation images and the mask at ``size``,
    the cameras of ``look``; ``fields`` are the View's other fields (elevation, meta, name, roll, original)."""
    out_mask = cv2.resize(look.warp_mask, (size, size), interpolation=cv2.INTER_NEAREST).astype(bool)
    return View(
        image=score_image(look.warp, size),
        generation_image=_to_tensor(generation_thumbnail(look.warp, size)),
        mask=torch.from_numpy(out_mask),
        K=torch.from_numpy(look.K_source.copy()),
        rect=look.rect,
        bbox=look.bbox,
        image_K=torch.from_numpy(look.K),
        **fields,
    )


def _unpack_render(source: Any, mask: Any, K: Any) -> tuple[Any, Any, Any, dict]:
    """A synthetic render's parts: ``(image, mask, K, meta)``, the given ``mask`` and ``K`` winning over the render's.

    A render is an object with ``image``, ``mask``, ``K`` and ``meta`` attributes (such as
    :class:`gen2sm.data.synthetic.Render`); any other ``source`` is returned as it is, with empty metadata.
    """
    if not all(hasattr(source, a) for a in ("image", "mask", "K", "meta")) or isinstance(source, torch.Tensor):
        return source, mask, K, {}
    return source.image, source.mask if mask is None else mask, source.K if K is None else K, dict(source.meta)


def _object_mask(rgb: np.ndarray, alpha: np.ndarray | None, mask: Any, white_threshold: int, min_object_size: int,
                 name: str, masker: Any = None) -> tuple[np.ndarray, str]:
    """``(mask (H, W) bool, method)`` of :func:`load_view`, from the source :func:`gen2sm.masks.automatic_masker`
    picks: the given ``mask``, the alpha channel, the non-white pixels, or ``masker``'s automatic mask.

    Raises:
        ValueError: a bad mask (:func:`_read_mask`), an empty one, an object whose bbox is smaller
            than ``min_object_size`` pixels on its longer side, or a refused automatic mask.
    """
    from gen2sm import masks

    h, w = rgb.shape[:2]
    chosen = masks.automatic_masker(mask, alpha is not None, rgb, masker, white_threshold)
    if chosen is not None:
        label = f"{name} (no alpha, no white background: an automatic mask)" if mask is None else name
        m, method = chosen(rgb, label), chosen.name
    elif mask is not None:
        m, method = _read_mask(mask, (h, w)), "given"
    elif alpha is not None:
        m, method = alpha > ALPHA_THRESHOLD, "alpha"
    else:
        m, method = ~is_white(rgb, white_threshold), "white background"
    if not m.any():
        raise ValueError(
            f"no object found in {name}: the mask is empty; pass mask=, or an image whose "
            "background is white or transparent"
        )
    ys, xs = np.nonzero(m)
    extent = (int(xs.max() - xs.min()) + 1, int(ys.max() - ys.min()) + 1)
    if max(extent) < int(min_object_size):
        raise ValueError(
            f"the object in {name} is only {extent[0]}x{extent[1]} pixels; at least {int(min_object_size)} "
            "pixels on its longer side are needed to estimate a pose: pass a larger image of it, or a correct mask"
        )
    return m, method


def _check_view_settings(elevation: float | None, size: Any, margin: float) -> float | None:
    """:func:`load_view`'s ``elevation`` as a float (or ``None``), after checking it, ``size`` and ``margin``.

    Raises:
        ValueError: an elevation outside [-90, 90], a size that is not an integer >= 8, or a margin outside [0, 1).
    """
    if elevation is not None:
        check_elevation(elevation, "elevation")
        elevation = float(elevation)
    if isinstance(size, bool) or not isinstance(size, (int, np.integer)) or size < 8:
        raise ValueError(f"size must be an integer >= 8, got {size!r}")
    if not (0.0 <= margin < 1.0):
        raise ValueError(f"margin must be in [0, 1), got {margin}")
    return elevation


def _intrinsics(K: Any, width: int, height: int) -> np.ndarray:
    """``(3, 3)`` float64 intrinsics from ``K`` (array, tensor or nested lists), or the default of a ``width × height`` image.

    The default is ``f = sqrt(w² + h²)`` with the principal point at the image centre.

    Raises:
        ValueError: ``K`` is not ``(3, 3)``, holds NaN/inf, or has a non-positive focal length.
    """
    Km = _default_K(width, height) if K is None else np.asarray(K.detach().cpu() if isinstance(K, torch.Tensor) else K, dtype=np.float64)
    if Km.shape != (3, 3):
        raise ValueError(f"K must have shape (3, 3), got {Km.shape}")
    check_finite(Km, "K")
    if Km[0, 0] <= 0 or Km[1, 1] <= 0:
        raise ValueError(f"K must have positive focal lengths, got fx={Km[0, 0]}, fy={Km[1, 1]}")
    return Km


# Gaussian prefilter (pixels of the original) of the mask before it is turned, so that the turned
# mask is the level set of an interpolated, anti-aliased silhouette rather than nearest pixels
# (0: nearest pixels; ``benchmarks/roll_framing.py`` compares them).
ROLL_MASK_SIGMA = 0.5


def _roll_camera(mask: np.ndarray, K: np.ndarray, roll: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The camera turned by ``roll`` degrees about its optical axis, on a canvas that holds all of the image:
    ``(H, K', mask')`` with the homography ``H = K' R_z(roll) K⁻¹`` from the image to the canvas, the
    canvas's intrinsics and the mask on it. The image itself is warped later, once, by the look-at
    homography composed with ``H``.

    The turned mask decides the framing (its bbox, :func:`look_at_homography`), so it should be the
    mask the turned camera would have seen. A nearest-pixel turn of a binary mask moves its edge by
    up to 0.7 px and the bbox, an extreme, takes the outermost of those jags: the framing of a query
    turned back by its true roll then differs from the upright render's, which moves the roll search's
    loss minimum near the pole (``benchmarks/roll_framing.py`` measures the difference).
    Instead the mask (near the object only) is blurred by a
    Gaussian of ``ROLL_MASK_SIGMA`` = 0.5 px, warped bilinearly and kept where it is ``>= 0.5``: a
    straight edge stays where it was to a small fraction of a pixel, and one-pixel specks vanish.
    Should nothing be left (an object of a few pixels), the nearest-pixel turn is used.
    """
    h, w = mask.shape
    side = int(np.ceil(np.hypot(w, h))) + 2
    K_new = K.copy()
    K_new[0, 2] += (side - w) / 2.0
    K_new[1, 2] += (side - h) / 2.0
    H = K_new @ geometry.rotation_z(roll).numpy() @ np.linalg.inv(K)
    rolled = np.zeros((side, side), dtype=bool)
    ys, xs = np.nonzero(mask)
    if len(xs) and ROLL_MASK_SIGMA > 0:
        pad = 2 + int(np.ceil(3.0 * ROLL_MASK_SIGMA))
        x0, y0 = max(int(xs.min()) - pad, 0), max(int(ys.min()) - pad, 0)
        x1, y1 = min(int(xs.max()) + pad, w - 1), min(int(ys.max()) + pad, h - 1)
        crop = cv2.GaussianBlur(mask[y0:y1 + 1, x0:x1 + 1].astype(np.float32), (0, 0), ROLL_MASK_SIGMA,
                                borderType=cv2.BORDER_CONSTANT)
        corners = np.array([[x0 - 1, y0 - 1, 1], [x1 + 1, y0 - 1, 1], [x0 - 1, y1 + 1, 1], [x1 + 1, y1 + 1, 1]], float) @ H.T
        uv = corners[:, :2] / corners[:, 2:]
        u0, v0 = (max(int(np.floor(c)), 0) for c in uv.min(axis=0))
        u1, v1 = (min(int(np.ceil(c)), side - 1) for c in uv.max(axis=0))
        if u1 >= u0 and v1 >= v0:
            shift = np.array([[1.0, 0.0, -u0], [0.0, 1.0, -v0], [0.0, 0.0, 1.0]])
            offset = np.array([[1.0, 0.0, x0], [0.0, 1.0, y0], [0.0, 0.0, 1.0]])
            part = cv2.warpPerspective(crop, shift @ H @ offset, (u1 - u0 + 1, v1 - v0 + 1), flags=cv2.INTER_LINEAR,
                                       borderMode=cv2.BORDER_CONSTANT, borderValue=0)
            rolled[v0:v1 + 1, u0:u1 + 1] = part >= 0.5
    if not rolled.any():
        rolled = cv2.warpPerspective(mask.astype(np.uint8), H, (side, side), flags=cv2.INTER_NEAREST,
                                     borderMode=cv2.BORDER_CONSTANT, borderValue=0).astype(bool)
    return H, K_new, rolled


def _warp_on_white(rgb: np.ndarray, mask: np.ndarray, H: np.ndarray, side: int) -> tuple[np.ndarray, np.ndarray]:
    """The image composited on white and its mask, both warped by the homography ``H`` into a ``side`` square:
    ``(image (S, S, 3) uint8 bilinear, white outside; mask (S, S) uint8 nearest, 0 outside)``."""
    composited = np.where(mask[..., None], rgb, np.uint8(255)).astype(np.uint8)
    warp = cv2.warpPerspective(
        composited, H, (side, side), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=(255, 255, 255)
    )
    warp_mask = cv2.warpPerspective(
        mask.astype(np.uint8), H, (side, side), flags=cv2.INTER_NEAREST, borderMode=cv2.BORDER_CONSTANT, borderValue=0
    )
    return warp, warp_mask
