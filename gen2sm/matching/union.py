"""Several matchers' matches together (``build_matcher("sift+flow")``): keypoints where flow fails, flow where keypoints are few."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from gen2sm.matching.base import Matcher, Matches

__all__ = ["UnionMatcher"]


class UnionMatcher(Matcher):
    """The matches of every matcher in ``matchers``, concatenated in their order.

    Args:
        matchers: two or more :class:`~gen2sm.matching.Matcher`.

    Raises:
        ValueError: fewer than two matchers, or something that is not a matcher.
    """

    def __init__(self, matchers: Sequence[Matcher]) -> None:
        matchers = list(matchers)
        if len(matchers) < 2 or not all(isinstance(m, Matcher) for m in matchers):
            raise ValueError(f"a union takes two or more gen2sm.matching.Matcher, got {matchers!r}")
        self.matchers = matchers
        self.name = "+".join(m.name for m in matchers)

    def identity(self) -> dict:
        return {"name": self.name, "matchers": [m.identity() for m in self.matchers]}

    def match(self, image0: Any, image1: Any) -> Matches:
        """Every part's matches, in order; ``info`` merges the parts' and adds ``matches_by_part`` (name: count)."""
        found = [m.match(image0, image1) for m in self.matchers]
        info: dict = {}
        for f in found:
            info.update(f.info)
        info["matches_by_part"] = {m.name: len(f) for m, f in zip(self.matchers, found)}
        return Matches(np.concatenate([f.points0 for f in found]), np.concatenate([f.points1 for f in found]),
                       np.concatenate([f.confidence for f in found]), info)
