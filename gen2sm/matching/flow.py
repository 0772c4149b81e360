r"""Dense correspondences from optical flow (OpenCV's DIS, no weights), kept where the flow is consistent both ways.

For two images of the same object seen from nearby viewpoints, the flow from the first to the second
gives a correspondence at every object pixel, where a keypoint detector finds a few dozen on a
plainly textured object. :class:`FlowMatcher` computes the flow both ways (DIS, Kroeger et al.
2016: ``cv2.DISOpticalFlow``) on the grey images and samples the first image's object pixels (not
white: :func:`gen2sm.matching.base.foreground`) every ``stride`` pixels; a sample is kept when the
backward flow at its end brings it back within ``max_fb_error`` pixels (forward–backward
consistency) and the end lies in the second image (a second image of another size is resized to
the first's for the flow; the ends are given in its own pixels). Its confidence is ``exp(-error)``.

Flow is a small-motion method: at a large viewpoint change it still returns a smooth field, which
an essential matrix may fit well and wrongly. Its **coverage** — the share of the samples kept —
drops there (on textured renders, from most of the object at a few degrees to a few percent beyond
a 40° change), so when it
is under ``min_coverage`` the matcher returns no matches at all (the flow is not trusted), and a
:class:`gen2sm.matching.UnionMatcher` of SIFT and flow (``"sift+flow"``, the essential
initializer's default) falls back to SIFT's keypoints.
"""

from __future__ import annotations

from typing import Any

import cv2
import numpy as np

from gen2sm.matching.base import Matcher, Matches, foreground, to_uint8

__all__ = ["FlowMatcher"]

_PRESETS = {"ultrafast": cv2.DISOPTICAL_FLOW_PRESET_ULTRAFAST, "fast": cv2.DISOPTICAL_FLOW_PRESET_FAST,
            "medium": cv2.DISOPTICAL_FLOW_PRESET_MEDIUM}


class FlowMatcher(Matcher):
    """Forward–backward consistent DIS optical flow sampled on the object (module docstring).

    Args:
        stride: sample spacing on the first image, pixels.
        max_fb_error: forward–backward error a kept sample may have, pixels.
        min_coverage: under this share of kept samples, no matches are returned (in [0, 1]).
        preset: DIS's preset, ``"ultrafast"``, ``"fast"`` or ``"medium"``.

    Raises:
        ValueError: a bad setting.
    """

    name = "flow"

    def __init__(self, stride: int = 4, max_fb_error: float = 1.0, min_coverage: float = 0.2, preset: str = "medium") -> None:
        if isinstance(stride, bool) or not isinstance(stride, int) or stride < 1:
            raise ValueError(f"stride must be a positive integer, got {stride!r}")
        if not max_fb_error > 0:
            raise ValueError(f"max_fb_error must be positive, got {max_fb_error}")
        if not 0.0 <= min_coverage <= 1.0:
            raise ValueError(f"min_coverage must be in [0, 1], got {min_coverage}")
        if preset not in _PRESETS:
            raise ValueError(f"preset must be one of {sorted(_PRESETS)}, got {preset!r}")
        self.stride, self.max_fb_error, self.min_coverage, self.preset = stride, float(max_fb_error), float(min_coverage), preset

    def identity(self) -> dict:
        return {"name": self.name, "stride": self.stride, "max_fb_error": self.max_fb_error,
                "min_coverage": self.min_coverage, "preset": self.preset}

    def coverage_and_matches(self, image0: Any, image1: Any) -> tuple[float, Matches]:
        """``(coverage, matches)`` before the ``min_coverage`` rule (module docstring)."""
        a, b = to_uint8(image0), to_uint8(image1)
        (h1, w1), (h, w) = b.shape[:2], a.shape[:2]
        if (h1, w1) != (h, w):  # the flow runs at the first image's size; the ends are scaled back below
            b = cv2.resize(b, (w, h), interpolation=cv2.INTER_AREA if h1 * w1 > h * w else cv2.INTER_LINEAR)
        ga, gb = cv2.cvtColor(a, cv2.COLOR_RGB2GRAY), cv2.cvtColor(b, cv2.COLOR_RGB2GRAY)
        dis = cv2.DISOpticalFlow_create(_PRESETS[self.preset])
        forward, backward = dis.calc(ga, gb, None), dis.calc(gb, ga, None)
        ys, xs = np.mgrid[self.stride // 2:h:self.stride, self.stride // 2:w:self.stride]
        ys, xs = ys.ravel(), xs.ravel()
        on = foreground(a)[ys, xs]
        ys, xs = ys[on], xs[on]
        if not len(ys):
            return 0.0, Matches.empty({"flow_coverage": 0.0})
        p0 = np.stack([xs, ys], 1).astype(np.float64)
        d = forward[ys, xs].astype(np.float64)
        p1 = p0 + d
        inside = (p1[:, 0] >= 0) & (p1[:, 0] <= w - 1) & (p1[:, 1] >= 0) & (p1[:, 1] <= h - 1)
        back = cv2.remap(backward, p1[:, 0].astype(np.float32).reshape(-1, 1), p1[:, 1].astype(np.float32).reshape(-1, 1),
                         cv2.INTER_LINEAR).reshape(-1, 2).astype(np.float64)
        error = np.linalg.norm(d + back, axis=1)
        keep = inside & (error < self.max_fb_error)
        scale = np.array([w1 / w, h1 / h])  # pixel centres: x_1 = (x + 0.5) * w1 / w - 0.5
        coverage = float(keep.mean())
        return coverage, Matches(p0[keep], (p1[keep] + 0.5) * scale - 0.5, np.exp(-error[keep]), {"flow_coverage": coverage})

    def match(self, image0: Any, image1: Any) -> Matches:
        """Consistent flow samples from ``image0`` to ``image1``; none when the coverage is under ``min_coverage``.

        The coverage is in the matches' ``info["flow_coverage"]`` either way (in [0, 1]).

        Images of different sizes: the flow runs at the first one's, and the ends are given in the
        second image's pixel coordinates.
        """
        coverage, m = self.coverage_and_matches(image0, image1)
        return m if coverage >= self.min_coverage else Matches.empty(m.info)
