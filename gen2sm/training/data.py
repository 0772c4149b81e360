r"""Rendered view banks and the pair sampler of the training set.

A :class:`ViewBank` holds, for every rendered view of every object, the two images the model sees at
inference, already prepared by the inference code path (:func:`gen2sm.images.load_view` at 256 px,
then the backbone's antialiased resize to the model size): the **score framing** (``View.image``:
query, targets, intermediate views) and the **generation framing** (``View.generation_image``: the
reference fed to generation, 220/256 of the size). Viewpoints are the *looked-at* viewpoints
(``View.meta["looked_at_viewpoint"]``), which the method estimates, in degrees.

Views are drawn with ``sin(elevation)`` uniform in ``[sin(-5°), sin(85°)]`` (the intermediate views
cover elevations 0…83°) and uniform azimuths; radius 1.8, 128-px renders with field of view 49.1°,
lit (the defaults of the synthetic renderer).
"""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F
from tqdm.auto import tqdm

__all__ = ["ViewBank", "render_view_bank", "PairBatch", "PairSampler", "ELEVATION_RANGE", "model_size", "sample_viewpoints"]

ELEVATION_RANGE = (-5.0, 85.0)


@dataclass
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
    """Render and prepare ``views_per_object`` random views of each object.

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
    from gen2sm.data.synthetic import Renderer, load_mesh
    from gen2sm.images import load_view

    imgs, gens, els, azs, idx = [], [], [], [], []
    for i, name in enumerate(tqdm(list(objects), desc="render", disable=not progress)):
        rng = np.random.default_rng(seed * 1_000_003 + i)
        with Renderer(load_mesh(name), size=render_size, lighting=lighting) as renderer:
            for el, az in sample_viewpoints(views_per_object, rng, elevation_range):
                view = load_view(renderer.render(float(el), float(az), radius))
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


@dataclass
class PairBatch:
    """A batch of (condition view, target view) pairs of the same object.

    Attributes:
        condition: ``(B, 3, S, S)`` float32 in [0, 1] (generation framing where drawn so).
        target: ``(B, 3, S, S)`` float32 in [0, 1], score framing.
        d_elevation, d_azimuth, d_radius: camera delta condition → target, radians, ``(B,)``.
        cond_index, target_index: rows of the bank.
        cond_elevation: absolute elevation of the condition views, radians, ``(B,)``.
    """

    condition: torch.Tensor
    target: torch.Tensor
    d_elevation: torch.Tensor
    d_azimuth: torch.Tensor
    d_radius: torch.Tensor
    cond_index: torch.Tensor
    target_index: torch.Tensor
    cond_elevation: torch.Tensor


class PairSampler:
    """Random pairs of views of one object, optionally weighting a subset of the objects.

    Args:
        bank: the views.
        generation_framing: probability that the condition is in the generation framing (the
            reference fed to generation is; intermediate views and the query are not).
        seed: seed of the draws.
        near_fraction: probability that the target is a **near** view of the condition (camera
            directions at most ``near_angle`` apart) when the object has one. Near pairs are what a
            small model can learn first — the target is close to a warp of the condition — and what
            the two-side score leans on (the intermediate views next to the query); far pairs need
            the whole object in memory.
        near_angle: the angle (degrees) of a near pair.
    """

    def __init__(self, bank: ViewBank, generation_framing: float = 0.3, seed: int = 0,
                 near_fraction: float = 0.0, near_angle: float = 50.0) -> None:
        self.bank = bank
        self.generation_framing = float(generation_framing)
        self.near_fraction = float(near_fraction)
        self.rng = np.random.default_rng(seed)
        order = torch.argsort(bank.object_index, stable=True)
        counts = torch.bincount(bank.object_index, minlength=len(bank.objects))
        self._order = order.numpy()
        self._start = np.concatenate([[0], np.cumsum(counts.numpy())[:-1]])
        self._count = counts.numpy()
        self.object_weights = (counts > 1).double().numpy()
        self._near = self._neighbours(float(near_angle)) if self.near_fraction > 0 else None

    def _neighbours(self, angle: float) -> list[np.ndarray]:
        """For every view (bank row), the other rows of its object within ``angle`` degrees."""
        el, az = np.radians(self.bank.elevation.numpy()), np.radians(self.bank.azimuth.numpy())
        u = np.stack([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)], axis=1)
        near: list[np.ndarray] = [np.empty(0, dtype=np.int64)] * len(self.bank)
        cos_max = math.cos(math.radians(angle))
        for o in range(len(self.bank.objects)):
            rows = self._order[self._start[o] : self._start[o] + self._count[o]]
            c = u[rows] @ u[rows].T
            for i, r in enumerate(rows):
                near[r] = rows[(c[i] >= cos_max) & (rows != r)]
        return near

    def pair_angle(self, cond_index: torch.Tensor, target_index: torch.Tensor) -> torch.Tensor:
        """Angle (degrees) between the camera directions of bank rows."""
        el = torch.deg2rad(self.bank.elevation.double())
        az = torch.deg2rad(self.bank.azimuth.double())
        a, b = cond_index, target_index
        c = torch.sin(el[a]) * torch.sin(el[b]) + torch.cos(el[a]) * torch.cos(el[b]) * torch.cos(az[a] - az[b])
        return torch.rad2deg(torch.arccos(c.clamp(-1, 1))).float()

    def set_object_weights(self, weights: np.ndarray) -> None:
        """Relative probability of drawing each object (objects with fewer than 2 views get 0)."""
        w = np.asarray(weights, dtype=np.float64) * (self._count > 1)
        if w.shape != (len(self.bank.objects),) or w.sum() <= 0:
            raise ValueError("object weights must be one non-negative number per object, not all zero")
        self.object_weights = w

    def sample(self, batch_size: int) -> PairBatch:
        """Draw ``batch_size`` pairs (different views of the same object)."""
        p = self.object_weights / self.object_weights.sum()
        obj = self.rng.choice(len(p), size=batch_size, p=p)
        n = self._count[obj]
        a = self.rng.integers(0, n)
        b = (a + self.rng.integers(1, n)) % n
        ci = self._order[self._start[obj] + a]
        ti = self._order[self._start[obj] + b]
        if self._near is not None:
            for k in np.flatnonzero(self.rng.uniform(size=batch_size) < self.near_fraction):
                cand = self._near[ci[k]]
                if cand.size:
                    ti[k] = cand[self.rng.integers(0, cand.size)]
        ci, ti = torch.from_numpy(ci), torch.from_numpy(ti)
        return self.pairs(ci, ti, self.rng.uniform(size=batch_size) < self.generation_framing)

    def pairs(self, cond_index: torch.Tensor, target_index: torch.Tensor, generation: np.ndarray | None = None) -> PairBatch:
        """The pairs of given bank rows (condition in the score framing unless ``generation``)."""
        bank = self.bank
        cond = bank.images[cond_index].float()
        if generation is not None and generation.any():
            g = torch.from_numpy(np.asarray(generation))
            cond[g] = bank.generation_images[cond_index[g]].float()
        d_el = torch.deg2rad(bank.elevation[target_index] - bank.elevation[cond_index])
        d_az = torch.deg2rad(bank.azimuth[target_index] - bank.azimuth[cond_index])
        return PairBatch(cond, bank.images[target_index].float(), d_el, d_az, torch.zeros_like(d_el), cond_index, target_index,
                         torch.deg2rad(bank.elevation[cond_index]))
