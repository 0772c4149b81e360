r"""Does a novel-view model see the camera? The pose-sensitivity gap.

For held-out pairs (condition view, target view of the same object, true delta Δ), the target is
noised at timestep ``t`` with a fixed noise ε, and the model's noise prediction is compared with ε
at the true delta and at the delta rotated in azimuth by 45°, 90°, …, 315°:

.. math:: \mathrm{gap}(t) = 1 - \frac{\overline{\mathrm{MSE}}(\Delta)}
          {\overline{\mathrm{MSE}}(\Delta + \text{rotations})},

the relative drop of the mean ε-MSE at the true pose against the mean over rotated poses (0 for a
pose-blind model; 1 if the true pose is predicted perfectly). The **rank-1 rate** is the fraction of
pairs whose true delta has the lowest MSE among the eight azimuths (chance 1/8). A pose-blind model
trained on the loss alone can look fine (low loss, good colours); this gap is what training of
gen2sm's own model is judged by (:mod:`gen2sm.training.curriculum` diagnoses it as training goes).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
import torch

from gen2sm.backbones.base import NovelViewBackbone

__all__ = ["PoseSensitivity", "pose_sensitivity", "diagnose_objects", "bank_sensitivity", "best_timestep_range", "bank_pairs", "all_bank_pairs", "ordered_pairs", "DEFAULT_TIMESTEPS", "DEFAULT_ROTATIONS"]

DEFAULT_TIMESTEPS = (100, 250, 400, 600, 800)
DEFAULT_ROTATIONS = (45.0, 90.0, 135.0, 180.0, 225.0, 270.0, 315.0)


@dataclass
class PoseSensitivity:
    """Result of :func:`pose_sensitivity`.

    Attributes:
        timesteps: the timesteps.
        gap: relative gap per timestep (see the module docstring).
        rank1: fraction of pairs whose true pose has the lowest MSE, per timestep (chance ``1 / (R + 1)``).
        mse_true: mean ε-MSE at the true pose, per timestep.
        mse_rotated: mean ε-MSE over rotated poses, per timestep.
        pairs: number of pairs.
        rotations: azimuth rotations (degrees).
    """

    timesteps: list[int]
    gap: list[float]
    rank1: list[float]
    mse_true: list[float]
    mse_rotated: list[float]
    pairs: int
    rotations: list[float] = field(default_factory=lambda: list(DEFAULT_ROTATIONS))

    def at(self, t: int) -> float:
        """The gap at timestep ``t`` (must be one of :attr:`timesteps`)."""
        if t not in self.timesteps:
            raise ValueError(f"timestep {t} was not measured; measured: {self.timesteps}")
        return self.gap[self.timesteps.index(t)]

    def to_dict(self) -> dict:
        return {
            "timesteps": self.timesteps, "gap": self.gap, "rank1": self.rank1, "mse_true": self.mse_true,
            "mse_rotated": self.mse_rotated, "pairs": self.pairs, "rotations": self.rotations,
        }

    def table(self) -> str:
        """A plain-text table, one row per timestep."""
        lines = [f"pose sensitivity over {self.pairs} pairs (rank-1 chance {1 / (len(self.rotations) + 1):.3f})",
                 "    t     gap   rank-1   mse(true)   mse(rotated)"]
        for t, g, r, a, b in zip(self.timesteps, self.gap, self.rank1, self.mse_true, self.mse_rotated):
            lines.append(f"{t:5d}  {100 * g:5.1f}%   {r:6.3f}   {a:9.5f}   {b:12.5f}")
        return "\n".join(lines)


@torch.no_grad()
def pose_sensitivity(
    backbone: NovelViewBackbone,
    condition: torch.Tensor,
    target: torch.Tensor,
    d_elevation: torch.Tensor,
    d_azimuth: torch.Tensor,
    d_radius: torch.Tensor | None = None,
    cond_elevation: torch.Tensor | None = None,
    timesteps: Sequence[int] = DEFAULT_TIMESTEPS,
    rotations: Sequence[float] = DEFAULT_ROTATIONS,
    seed: int = 0,
    batch_size: int = 256,
) -> PoseSensitivity:
    """Measure the pose-sensitivity gap of ``backbone`` on pairs.

    Args:
        backbone: any :class:`~gen2sm.backbones.base.NovelViewBackbone`.
        condition: condition images ``(P, 3, H, W)`` in [0, 1].
        target: target images ``(P, 3, H, W)`` in [0, 1] of the same objects.
        d_elevation, d_azimuth: true deltas condition → target, radians, ``(P,)``.
        d_radius: radius deltas ``(P,)`` (default 0).
        cond_elevation: absolute condition elevations, radians (needed by Stable Zero123).
        timesteps: integer timesteps to measure at.
        rotations: azimuth offsets of the wrong poses, degrees (none may be a multiple of 360).
        seed: seed of the noise (one draw per pair and timestep, shared by all poses).
        batch_size: rows per model call.

    Returns:
        A :class:`PoseSensitivity`.
    """
    p = condition.shape[0]
    if p < 1 or target.shape[0] != p or d_elevation.shape != (p,) or d_azimuth.shape != (p,):
        raise ValueError(
            f"need P >= 1 pairs with condition, target (P, 3, H, W) and deltas (P,); got {tuple(condition.shape)}, "
            f"{tuple(target.shape)}, {tuple(d_elevation.shape)}, {tuple(d_azimuth.shape)}"
        )
    if any(abs(r) % 360.0 == 0.0 for r in rotations) or not rotations:
        raise ValueError(f"rotations must be non-empty and contain no multiple of 360°, got {list(rotations)}")
    T = backbone.alphas_cumprod.numel()
    if any(not (0 <= int(t) < T) for t in timesteps):
        raise ValueError(f"timesteps must lie in [0, {T - 1}], got {list(timesteps)}")
    dev = backbone.device
    d_radius = torch.zeros(p) if d_radius is None else d_radius
    cond = backbone.encode(condition.to(dev))
    gen = torch.Generator().manual_seed(seed)
    x0 = backbone.encode_target(target.to(dev), gen)
    offsets = torch.tensor([0.0, *rotations], dtype=torch.float32)
    R = offsets.numel()
    out_gap, out_rank, out_true, out_rot = [], [], [], []
    for t in timesteps:
        noise = torch.randn(x0.shape, generator=gen, dtype=torch.float32).to(dev)
        tt = torch.full((p,), int(t), dtype=torch.int64, device=dev)
        x_t = backbone.add_noise(x0, noise, tt)
        mse = torch.empty(p, R)
        rows_pair = torch.arange(p).repeat_interleave(R)
        rows_rot = torch.arange(R).repeat(p)
        for i in range(0, p * R, batch_size):
            pi, ri = rows_pair[i : i + batch_size], rows_rot[i : i + batch_size]
            pdev = pi.to(dev)
            eps = backbone.predict_noise(
                x_t[pdev], tt[pdev], cond.select(pi),
                d_elevation[pi].float().to(dev),
                (d_azimuth[pi].float() + torch.deg2rad(offsets[ri])).to(dev),
                d_radius[pi].float().to(dev),
                None if cond_elevation is None else cond_elevation[pi].float().to(dev),
            )
            mse[pi, ri] = (eps.float() - noise[pdev]).pow(2).flatten(1).mean(1).cpu()
        m_true, m_rot = float(mse[:, 0].mean()), float(mse[:, 1:].mean())
        out_true.append(m_true)
        out_rot.append(m_rot)
        out_gap.append(1.0 - m_true / m_rot if m_rot > 0 else 0.0)
        out_rank.append(float((mse.argmin(1) == 0).float().mean()))
    return PoseSensitivity(list(map(int, timesteps)), out_gap, out_rank, out_true, out_rot, p, [float(r) for r in rotations])


def bank_pairs(bank, n_pairs: int, seed: int = 0) -> tuple[torch.Tensor, torch.Tensor]:
    """``n_pairs`` fixed random (condition, target) row pairs of a :class:`~gen2sm.data.view_bank.ViewBank`."""
    rng = np.random.default_rng(seed)
    obj = bank.object_index.numpy()
    cond, tgt = [], []
    by_obj = [np.flatnonzero(obj == i) for i in range(len(bank.objects))]
    by_obj = [r for r in by_obj if r.size > 1]
    if not by_obj:
        raise ValueError("the bank has no object with two views or more")
    for k in range(n_pairs):
        rows = by_obj[k % len(by_obj)]
        a, b = rng.choice(rows, size=2, replace=False)
        cond.append(a)
        tgt.append(b)
    return torch.as_tensor(cond), torch.as_tensor(tgt)


def ordered_pairs(groups: Sequence) -> tuple[torch.Tensor, torch.Tensor]:
    """Every ordered ``(a, b)`` pair of distinct rows with the same group label, ``(condition rows, target rows)``.

    Groups come in the order they first appear, rows in ascending order within a group.
    """
    members: dict = {}
    for row, g in enumerate(groups):
        members.setdefault(g, []).append(row)
    ci = [a for rows in members.values() for a in rows for b in rows if a != b]
    ti = [b for rows in members.values() for a in rows for b in rows if a != b]
    return torch.tensor(ci, dtype=torch.int64), torch.tensor(ti, dtype=torch.int64)


def all_bank_pairs(bank) -> tuple[torch.Tensor, torch.Tensor]:
    """Every ordered (condition, target) row pair of distinct views of the same object in a view bank."""
    return ordered_pairs(bank.object_index.tolist())


def diagnose_objects(
    backbone: NovelViewBackbone,
    objects: Sequence[str],
    views: int = 4,
    seed: int = 123,
    progress: bool = False,
    **kwargs,
) -> PoseSensitivity:
    """The pose-sensitivity gap on freshly rendered objects: all ordered pairs of ``views`` views each.

    Args:
        backbone: the model.
        objects: mesh specs (e.g. ``"procedural:100000"``; :func:`gen2sm.data.synthetic.load_mesh`).
        views: rendered views per object (at least 2).
        seed: seed of the viewpoints and of the noise.
        progress: a progress bar over the renders.
        **kwargs: more arguments of :func:`pose_sensitivity` (``timesteps``, ``rotations``, ...).

    Raises:
        ValueError: no objects, or fewer than two views.
    """
    from gen2sm.data.view_bank import render_view_bank

    if not objects or int(views) < 2:
        raise ValueError(f"need at least one object and two views per object, got {len(objects)} objects and {views} views")
    bank = render_view_bank(list(objects), int(views), seed=seed, progress=progress)
    ci, ti = all_bank_pairs(bank)
    return bank_sensitivity(backbone, bank, ci, ti, seed=seed, **kwargs)


def bank_sensitivity(backbone: NovelViewBackbone, bank, condition_rows: torch.Tensor, target_rows: torch.Tensor,
                     **kwargs) -> PoseSensitivity:
    """:func:`pose_sensitivity` on row pairs of a :class:`~gen2sm.data.view_bank.ViewBank` (true deltas from the bank).

    Args:
        backbone: the model.
        bank: the view bank (images and their viewpoints in degrees).
        condition_rows, target_rows: ``(P,)`` int64 rows of the condition and target views.
        **kwargs: more arguments of :func:`pose_sensitivity` (``timesteps``, ``seed``, ...).
    """
    ci, ti = condition_rows, target_rows
    return pose_sensitivity(
        backbone, bank.images[ci].float(), bank.images[ti].float(),
        torch.deg2rad(bank.elevation[ti] - bank.elevation[ci]), torch.deg2rad(bank.azimuth[ti] - bank.azimuth[ci]),
        cond_elevation=torch.deg2rad(bank.elevation[ci]), **kwargs,
    )


def best_timestep_range(
    diagnosis: dict, num_train_timesteps: int = 1000, half_width: float = 0.05
) -> list[float] | None:
    """The score's timestep range a model should be read at: around the timestep of highest rank-1.

    Args:
        diagnosis: a training diagnosis (``{name: PoseSensitivity.to_dict(), ...}`` plus other
            entries, as ``gen2sm.json``'s ``"diagnostics"``); the rank-1 rate is averaged over its
            pair sets.
        num_train_timesteps: length of the model's schedule.
        half_width: half the range's width, as a fraction of the schedule.

    Returns:
        ``[lo, hi]`` fractions of the schedule centred on the best timestep (clipped to [0, 1]), or
        ``None`` if the diagnosis has no pair sets.

    Example:
        >>> best_timestep_range({"a": {"timesteps": [250, 600], "rank1": [0.2, 0.3]}, "step": 7})
        [0.55, 0.65]
    """
    sets = [v for v in (diagnosis or {}).values() if isinstance(v, dict) and "timesteps" in v and "rank1" in v]
    if not sets:
        return None
    ts = sets[0]["timesteps"]
    sets = [s for s in sets if s["timesteps"] == ts]
    mean = [sum(s["rank1"][i] for s in sets) / len(sets) for i in range(len(ts))]
    best = ts[max(range(len(ts)), key=lambda i: mean[i])] / float(num_train_timesteps)
    lo, hi = max(0.0, best - half_width), min(1.0, best + half_width)
    return [round(lo, 6), round(hi, 6)]
