r"""``essential``: two-view feature matching and an essential matrix, no weights (the classical baseline).

Matches between the two prepared (look-at warped) images come from a :mod:`gen2sm.matching` plugin
(SIFT by default, LoFTR from a local file), kept where both ends are on the object. Each image's
pixels are normalised by its looked-at camera's intrinsics (:attr:`gen2sm.images.View.image_K`),
OpenCV's ``findEssentialMat`` (RANSAC, ``threshold`` in normalised units of ``ransac_px`` pixels)
and ``recoverPose`` give the rotation ``R_w`` of the warped query camera relative to the warped
reference camera (``x_q = R_w x_r``, OpenCV). With the reference's looked-at camera at
``(θ_r, 0)`` and no roll, the query's is ``R_w R(θ_r, 0)``, read as a viewpoint
(:func:`gen2sm.geometry.rotation_to_viewpoint`) and the roll left over. Refused (too few matches or
inliers) when the geometry is not determined; the confidence is the inlier share.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch

from gen2sm import geometry
from gen2sm.initializers.base import Initializer, InitializerRefused, Proposal
from gen2sm.matching import build_matcher

__all__ = ["EssentialInitializer"]


class EssentialInitializer(Initializer):
    """Feature matches + essential matrix (module docstring).

    Args:
        matcher: a :mod:`gen2sm.matching` name or matcher (default SIFT).
        matcher_options: the matcher's keyword arguments.
        min_matches: fewer foreground matches are refused.
        min_inliers: fewer RANSAC inliers are refused.
        ransac_px: RANSAC's threshold, pixels of the prepared image.
        confidence: RANSAC's confidence.

    Raises:
        ValueError: a bad setting.
    """

    name = "essential"

    def __init__(self, matcher: Any = "sift", matcher_options: dict | None = None, min_matches: int = 12, min_inliers: int = 10,
                 ransac_px: float = 1.0, confidence: float = 0.999) -> None:
        self.matcher = build_matcher(matcher, **dict(matcher_options or {}))
        if not (isinstance(min_matches, int) and min_matches >= 5 and isinstance(min_inliers, int) and min_inliers >= 5):
            raise ValueError(f"min_matches and min_inliers must be integers >= 5 (an essential matrix needs 5), got {min_matches}, {min_inliers}")
        if not (ransac_px > 0 and 0 < confidence < 1):
            raise ValueError(f"ransac_px must be > 0 and confidence in (0, 1), got {ransac_px}, {confidence}")
        self.min_matches, self.min_inliers, self.ransac_px, self.confidence = min_matches, min_inliers, float(ransac_px), float(confidence)

    def config(self) -> dict:
        return {"name": self.name, "matcher": self.matcher.config(), "min_matches": self.min_matches,
                "min_inliers": self.min_inliers, "ransac_px": self.ransac_px}

    def relative_rotation(self, reference: Any, query: Any) -> tuple[np.ndarray, dict]:
        """``(R_w (3, 3) float64, info)``: the warped query camera's rotation relative to the warped reference's.

        Raises:
            InitializerRefused: too few matches or inliers.
        """
        import cv2

        m = self.matcher.match_foreground(reference.image, query.image)
        info: dict = {"matches": len(m)}
        if len(m) < self.min_matches:
            raise InitializerRefused(f"essential: {len(m)} foreground matches between {reference.name} and {query.name}, "
                                     f"fewer than {self.min_matches}: the geometry is not determined")
        K0, K1 = (np.asarray(v.image_K if v.image_K is not None else v.K, dtype=np.float64) for v in (reference, query))
        x0 = cv2.undistortPoints(m.points0.reshape(-1, 1, 2), K0, None).reshape(-1, 2)
        x1 = cv2.undistortPoints(m.points1.reshape(-1, 1, 2), K1, None).reshape(-1, 2)
        threshold = self.ransac_px / float(np.sqrt(K0[0, 0] * K1[0, 0]))
        E, inliers = cv2.findEssentialMat(x0, x1, np.eye(3), method=cv2.RANSAC, prob=self.confidence, threshold=threshold)
        if E is None or E.shape != (3, 3) or inliers is None:
            raise InitializerRefused(f"essential: no essential matrix fits the {len(m)} matches of {reference.name} and {query.name}")
        n_in, R, _, _ = cv2.recoverPose(E, x0, x1, np.eye(3), mask=inliers.copy())
        info.update(inliers=int(n_in), inlier_share=float(n_in) / len(m))
        if n_in < self.min_inliers:
            raise InitializerRefused(f"essential: {n_in} inliers of {len(m)} matches between {reference.name} and {query.name}, "
                                     f"fewer than {self.min_inliers}: the geometry is not determined")
        return np.asarray(R, dtype=np.float64), info

    def propose(self, reference: Any, query: Any, reference_elevation: float) -> list[Proposal]:
        R_w, info = self.relative_rotation(reference, query)
        R_r = geometry.viewpoint_to_rotation(float(reference_elevation), 0.0).numpy()
        R_q = torch.from_numpy(R_w @ R_r)
        el, az = (float(v) for v in geometry.rotation_to_viewpoint(R_q))
        upright = geometry.viewpoint_to_rotation(el, az).numpy()
        Rz = R_q.numpy() @ upright.T  # the roll about the optical axis left over: R_q = R_z(roll) R(el, az)
        roll = float(np.degrees(np.arctan2(Rz[1, 0], Rz[0, 0])))
        return [Proposal(el, az % 360.0, roll, info["inlier_share"], info)]
