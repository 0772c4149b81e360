r"""``essential``: two-view feature matching and an essential matrix, no weights (the classical baseline).

Matches between the two images come from a :mod:`gen2sm.matching` plugin (by default ``"sift+flow"``:
SIFT keypoints and dense forward–backward consistent optical flow, which a plainly textured object
needs — SIFT alone finds a few dozen matches on it — and which drops out at large viewpoint changes,
:mod:`gen2sm.matching.flow`; or LoFTR from a local file), kept where both ends are on the object: by default the prepared (look-at
warped) images, which frame the object in all their pixels, or the full-resolution images inside
their masks (``images="original"``, :attr:`gen2sm.images.View.original`). Each image's pixels are normalised by its camera's intrinsics, OpenCV's
``findEssentialMat`` (RANSAC, ``threshold`` in normalised units of ``ransac_px`` pixels) and
``recoverPose`` give the relative rotation, turned into that of the warped cameras, ``R_w``
(``x_q = R_w x_r``, OpenCV; from the original cameras' ``R``, ``R_w = T_q R T_r^T`` with each view's
look-at turn ``T = rect R_z(roll)``). With the reference's looked-at camera at
``(θ_r, 0)`` and no roll, the query's is ``R_w R(θ_r, 0)``, read as a viewpoint
(:func:`gen2sm.geometry.rotation_to_viewpoint`) and the roll left over. Refused (too few matches or
inliers) when the geometry is not determined; the confidence is the inlier share.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from gen2sm.initializers.base import Initializer, InitializerRefused, Proposal, look_at_turn, proposal_from_rotation
from gen2sm.matching import build_matcher
from gen2sm.matching.base import on_mask

__all__ = ["EssentialInitializer"]


class EssentialInitializer(Initializer):
    """Feature matches + essential matrix (module docstring).

    Args:
        matcher: a :mod:`gen2sm.matching` name or matcher (default ``"sift+flow"``: SIFT alone finds
            few matches on a plainly textured object; ``benchmarks/photos.py --matcher`` measures the
            essential baseline with any of them).
        matcher_options: the matcher's keyword arguments (for a union, one mapping per part keyed by
            its name: ``{"flow": {"min_coverage": 0.3}}``).
        min_matches: fewer foreground matches are refused.
        min_inliers: fewer RANSAC inliers are refused.
        ransac_px: RANSAC's threshold, pixels of the prepared image.
        confidence: RANSAC's confidence.
        homography_share: take the homography's rotation when its RANSAC inliers reach this share
            of the essential matrix's (too little parallax; :meth:`relative_rotation`); above 1:
            only when the essential matrix has no fit.
        images: which images are matched: ``"prepared"`` (default: the look-at warped model-size
            images on white, with ``image_K``, which frame the object in all their pixels) or
            ``"original"`` (the full-resolution images inside their masks, with their own
            intrinsics, when the views keep them, :attr:`gen2sm.images.View.original`).

    Raises:
        ValueError: a bad setting.
    """

    name = "essential"

    @property
    def license(self) -> str:  # type: ignore[override]
        """No weights with SIFT and flow; else the matcher's weights' licence."""
        if set(self.matcher.name.split("+")) <= {"sift", "flow"}:
            return "n/a (no weights: OpenCV SIFT, DIS optical flow and RANSAC)"
        return f"the {self.matcher.name} matcher's weights' licence (LoFTR's: Apache-2.0)"

    def __init__(self, matcher: Any = "sift+flow", matcher_options: dict | None = None, min_matches: int = 12, min_inliers: int = 10,
                 ransac_px: float = 1.0, confidence: float = 0.999, homography_share: float = 0.95, images: str = "prepared") -> None:
        if images not in ("prepared", "original"):
            raise ValueError(f"images must be 'prepared' or 'original', got {images!r}")
        self.images = images
        self.matcher = build_matcher(matcher, **dict(matcher_options or {}))
        if not (isinstance(min_matches, int) and min_matches >= 5 and isinstance(min_inliers, int) and min_inliers >= 5):
            raise ValueError(f"min_matches and min_inliers must be integers >= 5 (an essential matrix needs 5), got {min_matches}, {min_inliers}")
        if not (ransac_px > 0 and 0 < confidence < 1):
            raise ValueError(f"ransac_px must be > 0 and confidence in (0, 1), got {ransac_px}, {confidence}")
        self.min_matches, self.min_inliers, self.ransac_px, self.confidence = min_matches, min_inliers, float(ransac_px), float(confidence)
        if not homography_share > 0:
            raise ValueError(f"homography_share must be > 0, got {homography_share}")
        self.homography_share = float(homography_share)

    def identity(self) -> dict:
        return {"name": self.name, "matcher": self.matcher.identity(), "min_matches": self.min_matches,
                "min_inliers": self.min_inliers, "ransac_px": self.ransac_px, "homography_share": self.homography_share,
                "images": self.images}

    def relative_rotation(self, reference: Any, query: Any) -> tuple[np.ndarray, dict]:
        """``(R_w (3, 3) float64, info)``: the warped query camera's rotation relative to the warped reference's.

        ``info["model"]`` says which fit gave it: ``"essential"``, or ``"homography"`` when a homography
        explains at least ``homography_share`` of the essential matrix's inliers (too little parallax
        to determine a translation: the same image twice, a pure rotation, a planar scene), whose
        rotation :math:`K_q^{-1} H K_r` (projected onto a rotation) is then taken.

        Raises:
            InitializerRefused: too few matches or inliers.
        """
        import cv2

        use_original = self.images == "original" and all(_has_original(v) for v in (reference, query))
        if use_original:  # the full-resolution images, their masks and intrinsics: the original cameras
            (a, mask0, K0), (b, mask1, K1) = ((v.original["image"], v.original["mask"], v.original["K"]) for v in (reference, query))
            m = self.matcher.match(a, b)
            if len(m):
                m = m.select(on_mask(mask0, m.points0) & on_mask(mask1, m.points1))
        else:  # the prepared (look-at warped, model-size) images on white
            m = self.matcher.match_foreground(reference.image, query.image)
            K0, K1 = (v.image_K if v.image_K is not None else v.K for v in (reference, query))
        K0, K1 = (np.asarray(k, dtype=np.float64) for k in (K0, K1))
        info: dict = {"matches": len(m), "images": "original" if use_original else "prepared", **m.info}
        if len(m) < self.min_matches:
            flow = (f" (flow kept {m.info['flow_coverage']:.0%} of the object's samples: a large change?)"
                    if "flow_coverage" in m.info else "")
            raise InitializerRefused(f"essential: {len(m)} foreground matches between {reference.name} and {query.name}, "
                                     f"fewer than {self.min_matches}: the geometry is not determined{flow}")
        x0 = cv2.undistortPoints(m.points0.reshape(-1, 1, 2).astype(np.float64), K0, None).reshape(-1, 2)
        x1 = cv2.undistortPoints(m.points1.reshape(-1, 1, 2).astype(np.float64), K1, None).reshape(-1, 2)
        threshold = self.ransac_px / float(np.sqrt(K0[0, 0] * K1[0, 0]))
        H, h_mask = cv2.findHomography(x0, x1, cv2.RANSAC, threshold)
        h_in = int(h_mask.sum()) if H is not None and h_mask is not None else 0
        n_in, R = 0, None
        try:
            E, inliers = cv2.findEssentialMat(x0, x1, np.eye(3), method=cv2.RANSAC, prob=self.confidence, threshold=threshold)
        except cv2.error:  # the five-point solver fails on degenerate matches (no parallax at all)
            E, inliers = None, None
        if E is not None and E.shape == (3, 3) and inliers is not None:
            n_in, R, _, _ = cv2.recoverPose(E, x0, x1, np.eye(3), mask=inliers.copy())
        info.update(homography_inliers=h_in, essential_inliers=int(n_in))
        if H is not None and h_in >= self.min_inliers and h_in >= self.homography_share * max(int(n_in), 1):
            info.update(model="homography", inliers=h_in, inlier_share=h_in / len(m))
            R = _nearest_rotation(H)  # normalised coordinates: H = R for a pure rotation
        elif R is None:
            raise InitializerRefused(f"essential: no essential matrix fits the {len(m)} matches of {reference.name} and {query.name}")
        else:
            info.update(model="essential", inliers=int(n_in), inlier_share=float(n_in) / len(m))
            if n_in < self.min_inliers:
                raise InitializerRefused(f"essential: {n_in} inliers of {len(m)} matches between {reference.name} and {query.name}, "
                                         f"fewer than {self.min_inliers}: the geometry is not determined")
        R = np.asarray(R, dtype=np.float64)
        if use_original:  # the original cameras' rotation, turned into the warped cameras' (x_warp = T x_orig)
            R = look_at_turn(query).numpy() @ R @ look_at_turn(reference).numpy().T
        return R, info

    def propose(self, reference: Any, query: Any, reference_elevation: float) -> list[Proposal]:
        R_w, info = self.relative_rotation(reference, query)
        return [proposal_from_rotation(R_w, reference_elevation, info["inlier_share"], info)]


def _has_original(view: Any) -> bool:
    o = getattr(view, "original", None)
    return isinstance(o, dict) and all(k in o for k in ("image", "mask", "K")) and getattr(view, "rect", None) is not None


def _nearest_rotation(H: np.ndarray) -> np.ndarray:
    """The rotation nearest a homography of normalised coordinates (its scale and sign removed; SVD)."""
    H = np.asarray(H, dtype=np.float64)
    U, _, Vt = np.linalg.svd(H)
    R = U @ Vt
    if np.linalg.det(R) < 0:
        R = U @ np.diag([1.0, 1.0, -1.0]) @ Vt
    return R
