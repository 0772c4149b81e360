r"""The pair sampler of the training set: (condition, target) pairs of views of one object.

The views are a :class:`gen2sm.data.view_bank.ViewBank` (rendered and prepared by the inference code
path; :func:`gen2sm.data.view_bank.render_view_bank`). :class:`PairSampler` draws pairs of distinct
views of one object, weighting objects as the curriculum says, and returns them with their camera
delta as a :class:`PairBatch`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import torch

from gen2sm.data.view_bank import ViewBank

__all__ = ["PairBatch", "PairSampler"]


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
