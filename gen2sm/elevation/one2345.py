r"""``one2345``: the One-2-3-45 elevation estimator (Liu et al., NeurIPS 2023), written for gen2sm.

The idea: a novel-view model generates the image from four viewpoints a small known offset ``o``
away — higher, lower, to the left and to the right. Where those four cameras sit relative to each
other depends on the unknown elevation :math:`\theta` of the image: cameras ``o`` degrees apart in
azimuth are related by a rotation about the world's vertical axis, whose direction in the camera
frame tilts with :math:`\theta`. So for each candidate :math:`\theta` the four cameras are
hypothesised at

.. math:: (\theta + o, 0),\quad (\theta - o, 0),\quad (\theta, -o),\quad (\theta, +o)

(elevation, azimuth in degrees; gen2sm's viewpoint convention, :mod:`gen2sm.geometry`; a positive
elevation delta is a higher camera, which Zero123 calls "polar −o"), feature matches between every
pair of generated views are scored against the epipolar geometry those hypothesised cameras imply,
and the elevation with the smallest error wins, coarse then fine.

The error of a pair is the confidence-weighted mean **Sampson distance** (the first-order
reprojection error of the optimal two-view triangulation, in pixels) of its matches under the
hypothesised fundamental matrix, each capped at ``max_error`` pixels so that a few wrong matches
cannot dominate; a pair whose hypothesised geometry is degenerate (no baseline, or matches that fix
no translation) scores every match at the cap, never as a perfect fit. The epipolar geometry is
kornia's (:mod:`kornia.geometry.epipolar`). The official code triangulates view pairs and reprojects
into the other views, which measures the same consistency with the third view added. A pair of
cameras on one meridian (the higher and the lower view, and the image with either) is the same rigid
configuration at every elevation and carries no signal; the other pairs do. The camera distance does
not matter (a common scale of the scene and the translations leaves every reprojection unchanged);
the intrinsics do: a generated view's ``meta["K"]`` when the backbone reports one (the oracle does),
else a pinhole camera with focal length ``focal × size`` and the principal point at the centre
(Zero123's 49.1° field of view: ``focal = 280/256``, which One-2-3-45 assumes).

Differences from the official code (stated, not hidden): matches come from a :mod:`gen2sm.matching`
plugin (SIFT by default; LoFTR from a local file as One-2-3-45 uses); the error is the capped
Sampson distance above, with each pair's translation direction fitted to its matches (only the
hypothesised rotations are trusted, ``translation="free"``); the image itself is matched too, as a
fifth view at the hypothesised elevation (``use_image``); the searched elevations are options
(``search="grid"``: ``elevation_range`` by ``coarse_step``, then the best ± ``coarse_step`` by
``fine_step``; ``search="official"``: the authors' candidates, :meth:`One2345Elevation.coarse_candidates`
and :meth:`~One2345Elevation.fine_candidates`). Which matches count (``drop``):

* ``"pairs"`` (gen2sm's default): a pair of views with fewer than ``min_matches`` matches is left
  out, and a repeat with fewer than ``min_pairs`` informative pairs left is dropped;
* ``"repeats"`` (the authors' code, which drops whole repeats, not pairs: a repeat in which some
  pair of views has fewer than ``min_matches`` matches — none, with the official ``min_matches=1``
  — is left out, every pair of a kept repeat counts).

If no repeat is usable the estimate is ``fallback`` degrees (official: 45°) and
``details["fallback"]`` is true. Official generation settings: DDIM "75" steps of the original LDM
sampler (77 steps, ``step_spacing="ldm"``, :func:`gen2sm.diffusion.ldm_ddim_timesteps`), guidance 3,
η = 1, 10 repeats on GSO, 5 on NAVI, 8 for custom images (``gen2sm eval --protocol paper`` sets
them all, :mod:`gen2sm.eval.protocol`).
"""

from __future__ import annotations

import math
import time
import warnings
from collections.abc import Sequence
from typing import Any

import numpy as np
import torch
from tqdm.auto import tqdm

from gen2sm import geometry
from gen2sm._checks import check_elevation, check_positive_int
from gen2sm.elevation.base import ElevationEstimate, ElevationEstimator
from gen2sm.images import MODEL_INPUTS
from gen2sm.matching import build_matcher
from gen2sm.matching.base import Matcher, Matches
from gen2sm.pixels import ZERO123_FOCAL, to_float, to_uint8

__all__ = ["One2345Elevation", "hypothesis_poses", "sampson_distance", "fundamental_matrix", "OFFSETS"]

#: the four generated views, as multiples of the offset: (elevation, azimuth) deltas from the image
OFFSETS = ((1.0, 0.0), (-1.0, 0.0), (0.0, -1.0), (0.0, 1.0))
#: view pairs whose relative rotation is the same at every elevation (the higher view, the lower view and the image, on one meridian)
UNINFORMATIVE = ((0, 1), (0, 4), (1, 4))


def hypothesis_poses(elevation: float, offset: float = 10.0, include_image: bool = False) -> np.ndarray:
    """``(4, 4, 4)`` float64 world-to-camera poses of the four views if the image is at ``elevation`` (degrees).

    Views at :data:`OFFSETS` × ``offset`` from the image's viewpoint ``(elevation, 0)``, unit distance;
    with ``include_image`` a fifth pose, the image's own, ``(5, 4, 4)``.

    Example:
        >>> P = hypothesis_poses(30.0)
        >>> [round(float(v), 6) for v in geometry.pose_to_viewpoint(P[0])[:2]]
        [40.0, 0.0]
    """
    el = [elevation + offset * de for de, _ in OFFSETS] + ([elevation] if include_image else [])
    az = [offset * da for _, da in OFFSETS] + ([0.0] if include_image else [])
    return geometry.viewpoint_to_pose(torch.tensor(el, dtype=torch.float64), torch.tensor(az, dtype=torch.float64)).numpy()


#: two camera centres closer than this (relative to their distance from the origin, at least 1) are the same
_SAME_CENTRE = 1e-9


def _camera_centre(P: np.ndarray) -> np.ndarray:
    """The centre ``-Rᵀ t`` of a world-to-camera pose ``(3, 4)`` or ``(4, 4)``."""
    return -P[:3, :3].T @ P[:3, 3]


def _same_centre(P0: np.ndarray, P1: np.ndarray) -> bool:
    """Whether two world-to-camera poses share their centre (no baseline: no epipolar geometry)."""
    C0, C1 = _camera_centre(P0), _camera_centre(P1)
    scale = max(1.0, float(np.linalg.norm(C0)), float(np.linalg.norm(C1)))
    return bool(np.linalg.norm(C1 - C0) <= _SAME_CENTRE * scale)


def _epipolar() -> Any:
    """kornia's epipolar-geometry module, imported on first use (importing gen2sm stays free of kornia)."""
    from kornia.geometry import epipolar

    return epipolar


def _fundamental_from_essential(E: torch.Tensor, K0: np.ndarray, K1: np.ndarray) -> np.ndarray:
    """``(*, 3, 3)`` float64 ``K1⁻ᵀ E K0⁻¹`` of essential matrices ``(*, 3, 3)`` (kornia's ``fundamental_from_essential``).

    Raises:
        ValueError: ``K0`` or ``K1`` is singular.
    """
    lead = E.shape[:-2]
    K0t, K1t = (torch.as_tensor(np.asarray(K, dtype=np.float64)).expand(*lead, 3, 3) for K in (K0, K1))
    F = _epipolar().fundamental_from_essential(E.double(), K0t, K1t).numpy()
    if not np.isfinite(F).all():
        raise ValueError(
            f"the intrinsics must be invertible (3, 3) matrices, got K0={np.asarray(K0).tolist()} and K1={np.asarray(K1).tolist()}"
        )
    return F


def fundamental_matrix(K0: np.ndarray, K1: np.ndarray, P0: np.ndarray, P1: np.ndarray) -> np.ndarray:
    r"""``(3, 3)`` float64 ``F`` with :math:`x_1^\top F x_0 = 0` for pixels ``x0`` of camera 0 and ``x1`` of camera 1.

    :math:`F = K_1^{-\top} [t]_\times R K_0^{-1}` for the motion ``(R, t)`` from camera 0 to camera 1
    (kornia's ``essential_from_Rt`` and ``fundamental_from_essential``); pixels are homogeneous
    ``(x, y, 1)``.

    Args:
        K0, K1: ``(3, 3)`` pixel intrinsics.
        P0, P1: ``(4, 4)`` or ``(3, 4)`` OpenCV world-to-camera poses.

    Raises:
        ValueError: the two cameras have the same centre (no baseline, so no epipolar geometry: ``F``
            would be zero and every match would fit it), or an intrinsics matrix is singular.

    Example:
        >>> K = np.array([[280.0, 0, 128], [0, 280.0, 128], [0, 0, 1]])
        >>> P = hypothesis_poses(30.0)
        >>> fundamental_matrix(K, K, P[0], P[2]).shape
        (3, 3)
    """
    P0, P1 = (np.asarray(P, dtype=np.float64) for P in (P0, P1))
    if _same_centre(P0, P1):
        raise ValueError(
            f"the two cameras have the same centre {_camera_centre(P0).round(9).tolist()}: with no baseline no epipolar "
            "geometry relates their pixels (F would be zero); pass two cameras at different positions"
        )
    R0, t0, R1, t1 = (torch.from_numpy(np.ascontiguousarray(a)) for a in (P0[:3, :3], P0[:3, 3:4], P1[:3, :3], P1[:3, 3:4]))
    return _fundamental_from_essential(_epipolar().essential_from_Rt(R0, t0, R1, t1), K0, K1)


def sampson_distance(F: np.ndarray, points0: np.ndarray, points1: np.ndarray) -> np.ndarray:
    r"""Sampson distances in pixels of matches ``points0[k] ↔ points1[k]`` under ``F`` (:func:`fundamental_matrix`).

    The first-order approximation of the distance to the closest pair of points that satisfy the
    epipolar constraint exactly, :math:`|x_1^\top F x_0| / \sqrt{(Fx_0)_1^2 + (Fx_0)_2^2 + (F^\top x_1)_1^2 + (F^\top x_1)_2^2}`
    (kornia's ``sampson_epipolar_distance``, ``squared=False``); it does not depend on the scale of ``F``.

    Args:
        F: ``(3, 3)`` fundamental matrix, or ``(H, 3, 3)`` matrices that all score the same matches.
        points0: ``(K, 2)`` pixels ``(x, y)`` of camera 0.
        points1: ``(K, 2)`` pixels of camera 1.

    Returns:
        ``(K,)`` float64 distances, or ``(H, K)`` for ``H`` matrices; ``inf`` for a match whose two
        epipolar lines both vanish, as under a zero ``F``.
    """
    Ft = torch.as_tensor(np.asarray(F, dtype=np.float64))
    x0, x1 = (torch.as_tensor(np.asarray(p, dtype=np.float64).reshape(-1, 2)) for p in (points0, points1))
    if Ft.ndim == 3:
        x0, x1 = x0[None], x1[None]
    return _epipolar().sampson_epipolar_distance(x0, x1, Ft, squared=False).numpy()


def _free_translation_F(K0: np.ndarray, K1: np.ndarray, R: np.ndarray, m: Matches, cap: float,
                        max_hypotheses: int = 256) -> np.ndarray | None:
    r"""The fundamental matrix with rotation ``R`` and the translation direction that best explains the matches.

    With ``R`` fixed the epipolar constraint :math:`\hat x_1^\top [t]_\times R \hat x_0 = 0` is linear
    in ``t``: :math:`t \cdot a = 0` with :math:`a = R \hat x_0 \times \hat x_1` (normalised camera
    coordinates), so two matches give :math:`t = a_i \times a_j`. Every pair of matches (or a fixed
    sample of ``max_hypotheses`` pairs, always the same for the same matches) is tried and the ``t``
    with the smallest sum of Sampson distances capped at ``cap`` wins (a RANSAC with a robust score).

    Returns:
        ``(3, 3)`` float64 ``F`` (:func:`fundamental_matrix`'s convention), or ``None`` when the
        matches fix no translation direction: fewer than two matches, or all their constraints
        parallel (e.g. repeated matches, or matches a pure rotation explains).
    """
    Ki0, Ki1 = np.linalg.inv(K0), np.linalg.inv(K1)
    x0 = np.concatenate([m.points0, np.ones((len(m), 1))], 1) @ Ki0.T
    x1 = np.concatenate([m.points1, np.ones((len(m), 1))], 1) @ Ki1.T
    a = np.cross(x0 @ R.T, x1)
    i, j = np.triu_indices(len(m), 1)
    if len(i) > max_hypotheses:
        pick = np.random.default_rng(len(m)).choice(len(i), max_hypotheses, replace=False)
        i, j = i[pick], j[pick]
    ts = np.cross(a[i], a[j])
    norms = np.linalg.norm(ts, axis=1)
    ts = ts[norms > 1e-12] / norms[norms > 1e-12, None]
    if not len(ts):
        return None
    E = _epipolar().cross_product_matrix(torch.from_numpy(ts)) @ torch.as_tensor(np.asarray(R, dtype=np.float64))
    Fs = _fundamental_from_essential(E, K0, K1)
    cost = np.minimum(sampson_distance(Fs, m.points0, m.points1), cap).sum(1)
    return Fs[int(np.argmin(cost))]


class One2345Elevation(ElevationEstimator):
    """The One-2-3-45 elevation estimator (module docstring).

    Args:
        matcher: ``"sift"`` (default, OpenCV, no weights), ``"loftr"`` (kornia, local weights) or a
            :class:`gen2sm.matching.Matcher`.
        matcher_weights: the LoFTR weights file (``matcher=loftr`` only).
        matcher_options: more keyword arguments of the matcher (e.g. ``{"ratio": 0.8}``).
        offset: the views' offset from the image, degrees (official 10).
        repeats: independent generations of the four views whose errors are summed (official 10 on
            GSO; a deterministic backbone such as the oracle needs 1).
        steps, guidance, eta: the generation's DDIM settings (official 75 → 77 steps, 3.0, 1.0).
        step_spacing: ``"scheduler"`` (the backbone's own DDIM spacing: ``steps`` steps) or ``"ldm"``
            (the original LDM sampler's, as the official code samples: every ``T // steps``-th
            timestep, :func:`gen2sm.diffusion.ldm_ddim_timesteps`).
        seed: generation seed of the first repeat (repeat ``k`` uses ``seed + k``).
        search: ``"grid"`` (the three settings below) or ``"official"`` (the authors' candidates,
            which ignore them: :meth:`coarse_candidates`, :meth:`fine_candidates`).
        elevation_range: ``(lo, hi)`` degrees searched (``search="grid"``).
        coarse_step: spacing of the coarse round, degrees; the fine round covers the best coarse
            elevation ± ``coarse_step`` at ``fine_step``.
        fine_step: spacing of the fine round, degrees.
        focal: focal length of the generated views as a fraction of their side, when the backbone
            does not report their ``K`` (default: Zero123's ``280/256``).
        max_error: each match's Sampson distance is capped at this many pixels (of a 256-px image;
            scaled with the image size).
        min_matches: a pair of views counts only with at least this many matches (``drop="pairs"``),
            or a repeat counts only if every pair has this many (``drop="repeats"``; official 1).
        min_pairs: a repeat is used only if at least this many of its informative pairs are (all but
            the pairs among the higher view, the lower view and the image, which share a meridian:
            module docstring).
        drop: ``"pairs"`` or ``"repeats"`` (module docstring: what is left out when matches are few).
        fallback: the elevation returned when no repeat is usable (official 45).
        prior_elevation: the condition elevation passed to backbones that need one to generate
            (Stable Zero123's ``relative+condition_elevation`` signature); others ignore it.
        reference_input: ``"generation"`` (the 220-px generation framing) or ``"score"`` image of the view.
        translation: ``"free"`` (default): only the hypothesised cameras' rotations are used, each
            pair's translation direction is fitted (a look-at warp moves a camera's optical axis off
            the object's origin, so hypothesised centres can be off); ``"hypothesis"``: the
            hypothesised poses as they are.
        use_image: also match the image itself, hypothesised at ``(elevation, 0)`` with its
            looked-at intrinsics (``View.image_K``), against the four views (not in the official code).
        pair_weight: ``"equal"`` (each pair's mean error counts once) or ``"matches"`` (× its match count).

    Raises:
        ValueError: an unknown matcher, LoFTR without weights, or a bad setting.
    """

    name = "one2345"

    def __init__(
        self,
        matcher: str | Matcher = "sift",
        matcher_weights: str | None = None,
        matcher_options: dict | None = None,
        offset: float = 10.0,
        repeats: int = 4,
        steps: int = 50,
        guidance: float = 3.0,
        eta: float = 1.0,
        seed: int = 0,
        step_spacing: str = "scheduler",
        search: str = "grid",
        elevation_range: Sequence[float] = (0.0, 89.0),
        coarse_step: float = 10.0,
        fine_step: float = 1.0,
        focal: float | None = None,
        max_error: float = 2.0,
        min_matches: int = 5,
        min_pairs: int = 2,
        fallback: float = 45.0,
        prior_elevation: float = 30.0,
        reference_input: str = "generation",
        translation: str = "free",
        use_image: bool = True,
        pair_weight: str = "equal",
        drop: str = "pairs",
    ) -> None:
        options = dict(matcher_options or {})
        if matcher_weights is not None:
            options["weights"] = matcher_weights
        if matcher == "sift" and "weights" in options:
            raise ValueError("matcher_weights is for matcher=loftr; SIFT needs no weights")
        self.matcher = build_matcher(matcher, **options)
        if not (math.isfinite(offset) and 0.0 < offset < 45.0):
            raise ValueError(f"offset must be in (0, 45) degrees, got {offset}")
        self.repeats = check_positive_int(repeats, "repeats")
        self.steps = check_positive_int(steps, "steps")
        self.min_matches = check_positive_int(min_matches, "min_matches")
        self.min_pairs = check_positive_int(min_pairs, "min_pairs")
        lo, hi = (float(v) for v in elevation_range)
        check_elevation(lo, "elevation_range[0]")
        check_elevation(hi, "elevation_range[1]")
        if not lo < hi:
            raise ValueError(f"elevation_range must be (lo, hi) with lo < hi, got {elevation_range}")
        if not (coarse_step > 0 and fine_step > 0 and max_error > 0):
            raise ValueError("coarse_step, fine_step and max_error must be positive")
        if focal is not None and not focal > 0:
            raise ValueError(f"focal must be positive, got {focal}")
        if reference_input not in MODEL_INPUTS:
            raise ValueError(f"reference_input must be 'generation' or 'score', got {reference_input!r}")
        check_elevation(fallback, "fallback")
        check_elevation(prior_elevation, "prior_elevation")
        self.offset, self.guidance, self.eta, self.seed = float(offset), float(guidance), float(eta), int(seed)
        self.elevation_range, self.coarse_step, self.fine_step = (lo, hi), float(coarse_step), float(fine_step)
        self.focal, self.max_error, self.fallback = focal, float(max_error), float(fallback)
        self.prior_elevation, self.reference_input = float(prior_elevation), reference_input
        if translation not in ("free", "hypothesis"):
            raise ValueError(f"translation must be 'free' or 'hypothesis', got {translation!r}")
        self.translation = translation
        if pair_weight not in ("equal", "matches"):
            raise ValueError(f"pair_weight must be 'equal' or 'matches', got {pair_weight!r}")
        self.use_image, self.pair_weight = bool(use_image), pair_weight
        for name, value, known in (("step_spacing", step_spacing, ("scheduler", "ldm")), ("search", search, ("grid", "official")),
                                   ("drop", drop, ("pairs", "repeats"))):
            if value not in known:
                raise ValueError(f"{name} must be one of {', '.join(map(repr, known))}, got {value!r}")
        if step_spacing == "ldm":
            from gen2sm.diffusion import ldm_ddim_timesteps

            ldm_ddim_timesteps(self.steps)  # a step count the LDM spacing can take
        self.step_spacing, self.search, self.drop = step_spacing, search, drop

    def identity(self) -> dict:
        return {
            "name": self.name, "matcher": self.matcher.identity(), "offset": self.offset, "repeats": self.repeats,
            "steps": self.steps, "guidance": self.guidance, "eta": self.eta, "seed": self.seed,
            "elevation_range": list(self.elevation_range), "coarse_step": self.coarse_step, "fine_step": self.fine_step,
            "focal": self.focal, "max_error": self.max_error, "min_matches": self.min_matches, "min_pairs": self.min_pairs, "fallback": self.fallback,
            "translation": self.translation, "use_image": self.use_image, "pair_weight": self.pair_weight,
            "step_spacing": self.step_spacing, "search": self.search, "drop": self.drop,
        }

    # -- the searched elevations -------------------------------------------------------------------
    def coarse_candidates(self) -> list[float]:
        """The coarse round's elevations (degrees), in the order ties are broken (the first wins).

        ``search="official"``: the authors' polar angles 11, 21, …, 81 (``arange(11, 90, 10)``), i.e.
        elevations 79, 69, …, 9; ``"grid"``: ``elevation_range`` by ``coarse_step``, ascending.
        """
        if self.search == "official":
            return [90.0 - c for c in range(11, 90, 10)]
        lo, hi = self.elevation_range
        return [float(e) for e in np.arange(lo, hi + 1e-9, self.coarse_step)]

    def fine_candidates(self, best: float) -> list[float]:
        """The fine round's elevations (degrees) around the coarse round's ``best``, in tie-break order.

        ``search="official"``: the polar angles ``c1 − 10 … c1 + 9`` by 1 around ``c1 = 90 − best``
        without polar 10 (the authors' ``arange(c1 - 10, c1 + 10, 1)`` minus 10): elevations
        ``best + 10`` down to ``best − 9``, never 80; ``"grid"``: ``best ± coarse_step`` by
        ``fine_step`` within ``elevation_range``, ascending.
        """
        if self.search == "official":
            c1 = int(round(90.0 - best))
            return [90.0 - c for c in range(c1 - 10, c1 + 10) if c != 10]
        lo, hi = self.elevation_range
        return [float(e) for e in np.arange(max(lo, best - self.coarse_step), min(hi, best + self.coarse_step) + 1e-9, self.fine_step)]

    def _steps(self, backbone: Any) -> Any:
        """What ``generate`` is given as ``steps``: the count, or the LDM spacing's timesteps."""
        if self.step_spacing == "scheduler":
            return self.steps
        from gen2sm.diffusion import NUM_TRAIN_TIMESTEPS, ldm_ddim_timesteps

        ab = getattr(backbone, "alphas_cumprod", None)
        return ldm_ddim_timesteps(self.steps, int(ab.shape[0]) if isinstance(ab, torch.Tensor) else NUM_TRAIN_TIMESTEPS).tolist()

    # -- the four views and their matches ----------------------------------------------------------
    def generate_views(self, backbone: Any, view: Any, repeat: int = 0, progress: bool = False) -> tuple[torch.Tensor, list[np.ndarray]]:
        """The four generated views of one repeat: ``(4, 3, S, S)`` float in [0, 1] (8-bit values) and their ``K`` s."""
        image = view.model_input(self.reference_input)
        dev = backbone.device
        d = torch.tensor(OFFSETS, dtype=torch.float64) * self.offset
        with torch.no_grad():
            cond = backbone.encode(image[None].to(dev), [view.meta])
            out = backbone.generate(
                cond.select(torch.zeros(len(OFFSETS), dtype=torch.int64)),
                torch.deg2rad(d[:, 0]).float().to(dev), torch.deg2rad(d[:, 1]).float().to(dev),
                torch.zeros(len(OFFSETS), device=dev),
                cond_elevation=torch.full((len(OFFSETS),), math.radians(self.prior_elevation), device=dev),
                steps=self._steps(backbone), guidance=self.guidance, eta=self.eta,
                generator=torch.Generator().manual_seed(self.seed + repeat), progress=progress,
            )
        images = to_float(to_uint8(out.images.float()))  # 8-bit, as the official code's PNGs
        size = images.shape[-1]
        nominal = np.array([[(self.focal or ZERO123_FOCAL) * size, 0.0, size / 2.0],
                            [0.0, (self.focal or ZERO123_FOCAL) * size, size / 2.0], [0.0, 0.0, 1.0]])
        Ks = []
        for m in out.meta:
            K = m.get("K") if isinstance(m, dict) and self.focal is None else None
            Ks.append(nominal if K is None else np.asarray(K, dtype=np.float64))
        return images, Ks

    def match_views(self, images: torch.Tensor) -> dict[tuple[int, int], Matches]:
        """Foreground matches of every pair ``(i, j)``, ``i < j``, of the generated views."""
        n = images.shape[0]
        return {(i, j): self.matcher.match_foreground(images[i], images[j]) for i in range(n) for j in range(i + 1, n)}

    # -- the error of an elevation -----------------------------------------------------------------
    def error(self, elevation: float, matches: dict[tuple[int, int], Matches], Ks: Sequence[np.ndarray], size: int) -> float:
        """Summed capped Sampson error (pixels) of one repeat's matches if the image is at ``elevation``.

        Each pair ``(i, j)`` adds the confidence-weighted mean of its matches' Sampson distances, each
        capped at ``max_error × size / 256`` (× its match count with ``pair_weight="matches"``). A pair
        whose hypothesised geometry is degenerate scores every match at the cap (uninformative, never
        perfect): with ``translation="hypothesis"`` two cameras at the same centre (e.g. the left and
        right views at elevation ±90°), with ``"free"`` matches that fix no translation direction
        (:func:`_free_translation_F`).

        Args:
            elevation: the hypothesised elevation of the image, degrees.
            matches: the matches of view pairs ``(i, j)`` (:meth:`match_views`); empty pairs add nothing.
            Ks: ``(3, 3)`` intrinsics of every view (four, or five with the image itself last).
            size: side of the views in pixels.
        """
        P = hypothesis_poses(elevation, self.offset, include_image=len(Ks) > len(OFFSETS))
        cap = self.max_error * size / 256.0
        total = 0.0
        for (i, j), m in matches.items():
            if not len(m):
                continue
            if self.translation == "free":
                F = _free_translation_F(Ks[i], Ks[j], P[j][:3, :3] @ P[i][:3, :3].T, m, cap)
            else:
                F = None if _same_centre(P[i], P[j]) else fundamental_matrix(Ks[i], Ks[j], P[i], P[j])
            d = np.full(len(m), cap) if F is None else np.minimum(sampson_distance(F, m.points0, m.points1), cap)
            w = np.maximum(m.confidence, 1e-6)
            total += float(np.sum(w * d) / np.sum(w)) * (len(m) if self.pair_weight == "matches" else 1.0)
        return total

    def estimate(self, backbone: Any, view: Any, progress: bool = False) -> ElevationEstimate:
        """The elevation of ``view``'s (looked-at) camera, degrees (module docstring)."""
        start = time.perf_counter()
        usable, counts = [], []
        for r in tqdm(range(self.repeats), desc="elevation", disable=not progress):
            images, Ks = self.generate_views(backbone, view, r)
            if self.use_image:  # the image itself, at (elevation, 0), with its looked-at intrinsics
                own = view.image
                if own.shape[-1] != images.shape[-1]:
                    own = torch.nn.functional.interpolate(own[None], size=images.shape[-2:], mode="area")[0]
                K_own = (Ks[0] if view.image_K is None else view.image_K.numpy()).astype(np.float64).copy()
                K_own[:2] *= images.shape[-1] / view.image.shape[-1]
                images, Ks = torch.cat([images, own[None].float()], 0), [*Ks, K_own]
            matches = self.match_views(images)
            n = [len(m) for m in matches.values()]
            counts.append(n)
            if self.drop == "repeats":  # the authors' rule: a repeat with a pair short of matches is left out whole
                if all(c >= self.min_matches for c in n):
                    usable.append((matches, Ks, images.shape[-1]))
                continue
            kept = {k: m for k, m in matches.items() if len(m) >= self.min_matches}
            if sum(1 for k in kept if k not in UNINFORMATIVE) >= self.min_pairs:
                usable.append((kept, Ks, images.shape[-1]))
        details: dict[str, Any] = {"matches": counts, "repeats_used": len(usable), "matcher": self.matcher.name}
        if not usable:
            warnings.warn(
                f"one2345: no repeat had {self.min_pairs} informative pairs of generated views of {view.name} with "
                f"{self.min_matches} matches each; "
                f"returning the fallback elevation {self.fallback}°", RuntimeWarning, stacklevel=2,
            )
            return ElevationEstimate(self.fallback, self.name, {**details, "fallback": True}, time.perf_counter() - start)

        def total(e: float) -> float:
            return sum(self.error(e, m, K, s) for m, K, s in usable)

        coarse = self.coarse_candidates()
        coarse_err = [total(e) for e in coarse]
        best = coarse[int(np.argmin(coarse_err))]
        fine = self.fine_candidates(best)
        fine_err = [total(e) for e in fine]
        elevation = fine[int(np.argmin(fine_err))]
        details.update({"fallback": False, "coarse": {"elevation": coarse, "error": coarse_err},
                        "fine": {"elevation": fine, "error": fine_err}})
        return ElevationEstimate(elevation, self.name, details, time.perf_counter() - start)
