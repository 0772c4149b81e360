r"""Rendered views prepared like a model's inputs: view banks and prepared views with their depth.

Both render ``views`` seeded viewpoints of each object (:func:`render_sampled_views`; object ``i``
draws from ``numpy.random.default_rng(seed * 1_000_003 + i)``): ``sin(elevation)`` stratified in
``[sin(-5°), sin(85°)]`` (:data:`ELEVATION_RANGE`; the intermediate views cover elevations 0…83°)
and stratified azimuths, both jittered (:func:`sample_viewpoints`); radius 1.8, 128-px renders with
field of view 49.1°, lit (the defaults of :class:`gen2sm.data.synthetic.Renderer`).

* A :class:`ViewBank` (:func:`render_view_bank`; training sets and the pose-sensitivity diagnosis)
  holds, for every view, the two images the model sees at inference, prepared by the inference code
  path (:func:`gen2sm.images.load_view` at 256 px, then the backbones' antialiased resize to the
  model size, :func:`model_size`): the **score framing** (``View.image``: query, targets,
  intermediate views) and the **generation framing** (``View.generation_image``: the reference fed
  to generation, 220/256 of the size). Viewpoints are the *looked-at* viewpoints
  (``View.meta["looked_at_viewpoint"]``), which the method estimates, in degrees.
* A :class:`PreparedView` (:func:`prepare_view`, :func:`render_prepared`; depth training and the
  non-learned predictors of :mod:`gen2sm.eval.ceilings`) is one render's score framing with its
  depth, intrinsics and pose in the **looked-at camera** (the render's camera turned to look at the
  object, :func:`gen2sm.images.look_at_homography`), at the model size. Depth is carried through the
  warp exactly: each model pixel's ray is the warped ray of an original pixel, and its depth is read
  at the nearest one.

Rendering needs the ``render`` extra (``pip install "gen2sm[render]"``); a bank read from a file
(:meth:`ViewBank.load`) does not.
"""

from __future__ import annotations

import dataclasses
import math
import os
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F
from tqdm.auto import tqdm

__all__ = ["ELEVATION_RANGE", "ViewBank", "PreparedView", "model_size", "sample_viewpoints", "render_sampled_views",
           "render_view_bank", "prepare_view", "render_prepared"]

#: elevation range (degrees) of the rendered views: ``sin(elevation)`` is stratified in it
ELEVATION_RANGE = (-5.0, 85.0)


@dataclasses.dataclass
class ViewBank:
    """Prepared views of several objects.

    Attributes:
        images: ``(V, 3, S, S)`` float16 in [0, 1], score framing.
        generation_images: ``(V, 3, S, S)`` float16 in [0, 1], generation framing.
        elevation: ``(V,)`` float32 looked-at elevations, degrees.
        azimuth: ``(V,)`` float32 looked-at azimuths, degrees.
        object_index: ``(V,)`` int64 index into ``objects``.
        objects: object names (``"procedural:<seed>"``, ``"duck"``, a mesh path, ...).
    """

    images: torch.Tensor
    generation_images: torch.Tensor
    elevation: torch.Tensor
    azimuth: torch.Tensor
    object_index: torch.Tensor
    objects: list[str]

    def __len__(self) -> int:
        return int(self.images.shape[0])

    def save(self, path: str | os.PathLike) -> Path:
        """Write the bank as one safetensors file (object names in its metadata)."""
        import json

        from safetensors.torch import save_file

        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        tensors = {k: getattr(self, k).contiguous() for k in ("images", "generation_images", "elevation", "azimuth", "object_index")}
        tmp = path.with_suffix(path.suffix + ".tmp")
        save_file(tensors, str(tmp), metadata={"objects": json.dumps(self.objects)})
        os.replace(tmp, path)
        return path

    @classmethod
    def load(cls, path: str | os.PathLike) -> ViewBank:
        """Read a bank written by :meth:`save`."""
        import json

        from safetensors import safe_open

        with safe_open(str(path), framework="pt") as f:
            objects = json.loads(f.metadata()["objects"])
            t = {k: f.get_tensor(k) for k in f.keys()}
        return cls(objects=objects, **t)

    def subset(self, objects: Sequence[int]) -> ViewBank:
        """The views of the objects with the given indices (indices renumbered)."""
        keep = torch.as_tensor(list(objects), dtype=torch.int64)
        rows = torch.isin(self.object_index, keep)
        remap = torch.full((len(self.objects),), -1, dtype=torch.int64)
        remap[keep] = torch.arange(keep.numel())
        return ViewBank(
            self.images[rows], self.generation_images[rows], self.elevation[rows], self.azimuth[rows],
            remap[self.object_index[rows]], [self.objects[i] for i in keep.tolist()],
        )

    @staticmethod
    def cat(banks: Sequence[ViewBank]) -> ViewBank:
        """Concatenate banks (object indices offset)."""
        offsets = np.cumsum([0] + [len(b.objects) for b in banks[:-1]])
        return ViewBank(
            torch.cat([b.images for b in banks]), torch.cat([b.generation_images for b in banks]),
            torch.cat([b.elevation for b in banks]), torch.cat([b.azimuth for b in banks]),
            torch.cat([b.object_index + int(o) for b, o in zip(banks, offsets)]),
            [name for b in banks for name in b.objects],
        )


@dataclasses.dataclass
class PreparedView:
    """A render prepared like a model input, with its depth and looked-at camera.

    Attributes:
        image: ``(3, S, S)`` float32 in [0, 1] (the score framing at the model size).
        mask: ``(S, S)`` bool object mask.
        depth: ``(S, S)`` float32 depth in the looked-at camera, 0 off the object.
        K: ``(3, 3)`` float64 intrinsics of the looked-at camera at ``S`` pixels (pixel centres at integers).
        pose: ``(4, 4)`` float64 world-to-camera pose of the looked-at camera (OpenCV).
        elevation, azimuth: the looked-at viewpoint, degrees.
        object: the object's name.
    """

    image: torch.Tensor
    mask: torch.Tensor
    depth: torch.Tensor
    K: torch.Tensor
    pose: torch.Tensor
    elevation: float
    azimuth: float
    object: str


def model_size(image: torch.Tensor, size: int) -> torch.Tensor:
    """The backbones' resize (``UNetBackbone._model_input``) of one image ``(C, H, W)``: antialiased bilinear to ``size``."""
    return F.interpolate(image[None], size=(size, size), mode="bilinear", align_corners=False, antialias=True)[0]


def sample_viewpoints(n: int, rng: np.random.Generator, elevation_range: tuple[float, float] = ELEVATION_RANGE) -> np.ndarray:
    """``(n, 2)`` (elevation, azimuth) in degrees: stratified ``sin(elevation)`` and azimuth, jittered."""
    lo, hi = (math.sin(math.radians(e)) for e in elevation_range)
    k = (np.arange(n) + rng.uniform(size=n)) / n
    z = lo + (hi - lo) * rng.permutation(k)
    az = 360.0 * (np.arange(n) + rng.uniform(size=n)) / n
    return np.stack([np.degrees(np.arcsin(z)), az], axis=1)


def render_sampled_views(
    objects: Sequence[str],
    views_per_object: int,
    seed: int = 0,
    render_size: int = 128,
    lighting: str = "lit",
    radius: float = 1.8,
    elevation_range: tuple[float, float] = ELEVATION_RANGE,
    progress: bool = False,
) -> Iterator[tuple[int, Any]]:
    """Render ``views_per_object`` seeded viewpoints (:func:`sample_viewpoints`) of each object, one renderer each.

    Args:
        objects: mesh names for :func:`gen2sm.data.synthetic.load_mesh` (``"procedural:<seed>"``, ...).
        views_per_object: views per object.
        seed: seed of the viewpoints (object ``i`` uses ``seed * 1_000_003 + i``).
        render_size: side of the renders.
        lighting: ``"lit"`` or ``"flat"``.
        radius: camera distance.
        elevation_range: elevation range (degrees) of the views.
        progress: a progress bar over the objects.

    Yields:
        ``(object index, render)``, object by object, each render a
        :class:`gen2sm.data.synthetic.Render`.
    """
    from gen2sm.data.synthetic import Renderer, load_mesh

    for i, name in enumerate(tqdm(list(objects), desc="render", disable=not progress)):
        rng = np.random.default_rng(seed * 1_000_003 + i)
        with Renderer(load_mesh(name), size=render_size, lighting=lighting) as renderer:
            for el, az in sample_viewpoints(views_per_object, rng, elevation_range):
                yield i, renderer.render(float(el), float(az), radius)


def render_view_bank(
    objects: Sequence[str],
    views_per_object: int,
    seed: int = 0,
    size: int = 32,
    render_size: int = 128,
    lighting: str = "lit",
    radius: float = 1.8,
    elevation_range: tuple[float, float] = ELEVATION_RANGE,
    progress: bool = True,
) -> ViewBank:
    """Render and prepare ``views_per_object`` random views of each object (:func:`render_sampled_views`).

    Args:
        objects: mesh names for :func:`gen2sm.data.synthetic.load_mesh` (``"procedural:<seed>"``, ...).
        views_per_object: views per object.
        seed: seed of the viewpoints (object ``i`` uses ``seed * 1_000_003 + i``).
        size: model size of the stored images.
        render_size: side of the renders before preparation.
        lighting: ``"lit"`` or ``"flat"``.
        radius: camera distance.
        elevation_range: elevation range (degrees) of the views.
        progress: show a progress bar.

    Returns:
        The :class:`ViewBank`.
    """
    from gen2sm.images import load_view

    imgs, gens, els, azs, idx = [], [], [], [], []
    for i, render in render_sampled_views(objects, views_per_object, seed, render_size, lighting, radius, elevation_range,
                                          progress):
        view = load_view(render)
        imgs.append(model_size(view.image, size).half())
        gens.append(model_size(view.generation_image, size).half())
        la = view.meta["looked_at_viewpoint"]
        els.append(la["elevation"])
        azs.append(la["azimuth"])
        idx.append(i)
    return ViewBank(
        torch.stack(imgs), torch.stack(gens), torch.tensor(els, dtype=torch.float32),
        torch.tensor(azs, dtype=torch.float32), torch.tensor(idx, dtype=torch.int64), list(objects),
    )


def prepare_view(render: Any, size: int = 32, margin: float = 0.05) -> PreparedView:
    """A :class:`PreparedView` of a render (module docstring).

    Args:
        render: a :class:`gen2sm.data.synthetic.Render` with its ``depth``.
        size: side ``S`` of the prepared images.
        margin: look-at margin on each side of the object's box (:func:`gen2sm.images.load_view`).

    Raises:
        ValueError: the render has no depth (one read back from a file).
    """
    from gen2sm.images import load_view, look_at_homography
    from gen2sm.pixels import FLOAT_MASK_THRESHOLD

    if render.depth is None:
        raise ValueError("the render has no depth; render it with gen2sm.data.synthetic.Renderer")
    view = load_view(render, margin=margin)
    image = model_size(view.image, size)
    mask = F.interpolate(view.mask[None, None].float(), size=(size, size), mode="area")[0, 0] > FLOAT_MASK_THRESHOLD
    K = np.asarray(render.K, dtype=np.float64)
    H, K_new, rect, _, side = look_at_homography(render.mask, K, margin=margin)
    scale = size / side
    c = (np.arange(size) + 0.5) / scale - 0.5  # model pixel centres in warp coordinates
    gx, gy = np.meshgrid(c, c)
    warp_pts = np.stack([gx, gy, np.ones_like(gx)], -1).reshape(-1, 3)
    raw = warp_pts @ np.linalg.inv(H).T
    u, v = raw[:, 0] / raw[:, 2], raw[:, 1] / raw[:, 2]
    h, w = render.depth.shape
    ui, vi = np.clip(np.round(u).astype(int), 0, w - 1), np.clip(np.round(v).astype(int), 0, h - 1)
    z_raw = render.depth[vi, ui].astype(np.float64)
    rays = np.stack([u, v, np.ones_like(u)], -1) @ np.linalg.inv(K).T  # (P, 3), z = 1
    points = rays * z_raw[:, None] @ rect.numpy().T  # looked-at camera coordinates
    depth = np.where(z_raw > 0, points[:, 2], 0.0).reshape(size, size).astype(np.float32)
    depth = np.where(mask.numpy(), depth, 0.0).astype(np.float32)
    K_s = np.array([[K_new[0, 0] * scale, 0.0, (K_new[0, 2] + 0.5) * scale - 0.5],
                    [0.0, K_new[1, 1] * scale, (K_new[1, 2] + 0.5) * scale - 0.5], [0.0, 0.0, 1.0]])
    pose = np.eye(4)
    pose[:3, :3] = rect.numpy() @ render.pose[:3, :3]
    pose[:3, 3] = rect.numpy() @ render.pose[:3, 3]
    la = view.meta["looked_at_viewpoint"]
    return PreparedView(image.float(), mask, torch.from_numpy(depth), torch.from_numpy(K_s), torch.from_numpy(pose),
                        float(la["elevation"]), float(la["azimuth"]), str(render.object_name))


def render_prepared(
    objects: Sequence[str], views: int, seed: int = 123, size: int = 32, render_size: int = 128, progress: bool = False
) -> list[PreparedView]:
    """``views`` prepared views of each object, at the viewpoints :func:`render_view_bank` draws for the same seed."""
    return [prepare_view(render, size) for _, render in render_sampled_views(objects, views, seed, render_size, progress=progress)]
