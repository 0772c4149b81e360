r"""What geometry alone gives: the pose-sensitivity gap of non-learned predictors (the ceilings).

A learned novel-view model is read against predictors that need no learning, on the same held-out
pairs (:mod:`gen2sm.eval.diagnose` for the gap and the rank-1 rate). Each predictor maps the
condition view and a candidate camera to a predicted target :math:`\hat x_0` (``2 x - 1`` at the
model size); it ignores the noisy target, so its ε gap at any timestep equals its :math:`x_0` gap,

.. math:: \mathrm{gap} = 1 - \overline{\|\hat x_0(\Delta) - x_0\|^2} \,/\, \overline{\|\hat x_0(\Delta + \omega) - x_0\|^2},

with :math:`\omega` the azimuth rotations of the wrong candidates (45…315°):

* ``copy`` — the condition itself (pose-blind: 0 by construction, the rank-1 rate is chance);
* ``sphere`` — the condition warped through the proxy sphere of the shipped model's
  ``camera_warp`` pathway (:func:`gen2sm.backbones.pathways.sphere_warp`);
* ``plane`` — the object's pixels forward-splatted at one depth, the looked-at camera's distance
  to the origin (:func:`gen2sm.backbones.splat.forward_splat`): geometry without depth;
* ``splat`` — forward-splatted with the **true** depth of the render;
* ``splat_pred`` — forward-splatted with the depth a :class:`gen2sm.backbones.depth.DepthNet`
  predicts from the condition image (learned, but trained on depth only);
* ``camera_splat`` — what the ``camera_splat`` pathway gives a model: the predicted depth splatted
  between the *nominal* cameras of the viewpoint delta (:func:`gen2sm.backbones.pathways.depth_splat`;
  no intrinsics, the object's pixels found from the image), so it also pays for the framing that a
  Zero123 delta does not carry.

Views are :class:`gen2sm.data.view_bank.PreparedView` s (:func:`gen2sm.data.view_bank.render_prepared`:
the render's camera turned to look at the object, at the model size, with its depth); a candidate
rotated by ``ω`` is the true target camera rotated about the world's z axis by ``ω``.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import torch

from gen2sm.data.view_bank import PreparedView
from gen2sm.eval.diagnose import DEFAULT_ROTATIONS, bank_sensitivity, ordered_pairs

__all__ = ["PREDICTORS", "predict_x0", "ceilings", "rank1_rate", "pairs_of", "model_sensitivity"]

#: the non-learned predictors (module docstring); ``splat_pred`` and ``camera_splat`` need a depth network
PREDICTORS = ("copy", "sphere", "plane", "splat", "splat_pred", "camera_splat")


def _rotated_pose(pose: torch.Tensor, omega_deg: float) -> torch.Tensor:
    """The camera rotated about the world's z axis by ``omega`` (its world-to-camera pose)."""
    a = np.radians(omega_deg)
    Rz = torch.tensor([[np.cos(a), -np.sin(a), 0.0], [np.sin(a), np.cos(a), 0.0], [0.0, 0.0, 1.0]], dtype=torch.float64)
    out = pose.clone()
    out[:3, :3] = pose[:3, :3] @ Rz.T
    return out


def predict_x0(name: str, cond: PreparedView, target_pose: torch.Tensor, d_elevation: float, d_azimuth: float,
               depth_net=None) -> torch.Tensor:
    """A predictor's :math:`\\hat x_0` ``(3, S, S)`` in ``2 x - 1`` for a condition and a candidate camera.

    ``target_pose`` is the candidate's world-to-camera pose (``splat``, ``plane``); ``d_elevation`` and
    ``d_azimuth`` (degrees) its viewpoint delta from the condition (``sphere``).
    """
    from gen2sm.backbones.pathways import sphere_warp
    from gen2sm.backbones.splat import forward_splat, relative_pose

    x = 2.0 * cond.image[None] - 1.0
    if name == "copy":
        return x[0]
    if name == "sphere":
        warped, _ = sphere_warp(x, torch.tensor([np.radians(d_elevation)]), torch.tensor([np.radians(d_azimuth)]), torch.zeros(1),
                                cond_elevation=torch.tensor([np.radians(cond.elevation)]))
        return warped[0]
    if name == "camera_splat":
        from gen2sm.backbones.pathways import depth_splat

        if depth_net is None:
            raise ValueError("the camera_splat predictor needs a depth network (depth_net=, or --depth-net FOLDER)")
        with torch.no_grad():
            pred = depth_net(cond.image[None])
            maps = depth_splat(x, pred, torch.tensor([np.radians(d_elevation)]), torch.tensor([np.radians(d_azimuth)]),
                               torch.zeros(1), cond_elevation=torch.tensor([np.radians(cond.elevation)]))
        return maps[0, :3]
    if name in ("plane", "splat", "splat_pred"):
        depth = cond.depth
        if name == "splat_pred":
            if depth_net is None:
                raise ValueError("the splat_pred predictor needs a depth network (depth_net=, or --depth-net FOLDER)")
            with torch.no_grad():
                pred = depth_net(cond.image[None])[0, 0]
            depth = torch.where(cond.mask, pred, torch.zeros_like(pred))
        if name == "plane":
            origin_depth = float(cond.pose[2, 3])  # the fronto-parallel plane through the world origin
            depth = torch.where(cond.mask, torch.full_like(depth, origin_depth), torch.zeros_like(depth))
        R, t = relative_pose(cond.pose[None], target_pose[None])
        warped, _, _ = forward_splat(x, depth[None, None], cond.K, R, t, background=1.0)
        return warped[0]
    raise ValueError(f"unknown predictor {name!r}; known: {PREDICTORS}")


def rank1_rate(mse: torch.Tensor) -> float:
    """Fraction of pairs whose true candidate (column 0) has the lowest error; a tie shares the win.

    A pair whose true candidate ties with ``k`` others at the minimum counts ``1 / (k + 1)``, so a
    pose-blind predictor (all candidates equal) scores chance, ``1 / columns``.
    """
    best = mse.min(1).values
    at_min = (mse == best[:, None])
    wins = at_min[:, 0].double() / at_min.sum(1).double()
    return float(wins.mean())


def ceilings(
    views: Sequence[PreparedView],
    pairs: tuple[torch.Tensor, torch.Tensor],
    predictors: Sequence[str] = ("copy", "sphere", "plane", "splat"),
    rotations: Sequence[float] = DEFAULT_ROTATIONS,
    depth_net=None,
) -> dict[str, dict[str, float]]:
    """The gap and the rank-1 rate of each predictor on ``(condition, target)`` row pairs of ``views``.

    Returns:
        ``{predictor: {"gap": ..., "rank1": ..., "pairs": P}}`` (chance rank-1 ``1 / (len(rotations) + 1)``).
    """
    unknown = sorted(set(predictors) - set(PREDICTORS))
    if unknown:
        raise ValueError(f"unknown predictor(s) {unknown}; known: {list(PREDICTORS)}")
    ci, ti = pairs
    offsets = [0.0, *[float(r) for r in rotations]]
    out = {}
    for name in predictors:
        mse = torch.empty(len(ci), len(offsets), dtype=torch.float64)
        for p, (c, t) in enumerate(zip(ci.tolist(), ti.tolist())):
            cond, tgt = views[c], views[t]
            x0 = 2.0 * tgt.image - 1.0
            for k, om in enumerate(offsets):
                pred = predict_x0(name, cond, _rotated_pose(tgt.pose, om), tgt.elevation - cond.elevation,
                                  tgt.azimuth - cond.azimuth + om, depth_net)
                mse[p, k] = float((pred - x0).pow(2).mean())
        m_true, m_rot = float(mse[:, 0].mean()), float(mse[:, 1:].mean())
        out[name] = {"gap": 1.0 - m_true / m_rot if m_rot > 0 else 0.0, "rank1": rank1_rate(mse), "pairs": int(len(ci))}
    return out


def pairs_of(views: Sequence[PreparedView]) -> tuple[torch.Tensor, torch.Tensor]:
    """Every ordered pair of distinct views of the same object, ``(condition rows, target rows)``."""
    return ordered_pairs([v.object for v in views])


def model_sensitivity(backbone, views: Sequence[PreparedView], pairs: tuple[torch.Tensor, torch.Tensor], **kwargs):
    """:func:`gen2sm.eval.diagnose.bank_sensitivity` of a model on the same pairs as :func:`ceilings`."""
    from types import SimpleNamespace

    bank = SimpleNamespace(images=torch.stack([v.image for v in views]),
                           elevation=torch.tensor([v.elevation for v in views], dtype=torch.float64),
                           azimuth=torch.tensor([v.azimuth for v in views], dtype=torch.float64))
    return bank_sensitivity(backbone, bank, *pairs, **kwargs)
