"""Feature matchers between two images (used by the One-2-3-45 elevation estimator).

``base.py`` (the :class:`Matcher` interface, :class:`Matches`), and one file per matcher:
``sift.py`` (OpenCV SIFT + Lowe's ratio test, no weights, the default) and ``loftr.py`` (kornia's
LoFTR from a local weights file). :func:`build_matcher` makes one from its name.
"""

from typing import Any

from gen2sm.matching.base import MATCHERS, Matcher, Matches
from gen2sm.matching.loftr import LoFTRMatcher
from gen2sm.matching.sift import SIFTMatcher

__all__ = ["MATCHERS", "Matcher", "Matches", "build_matcher", "LoFTRMatcher", "SIFTMatcher"]


def build_matcher(matcher: Matcher | str, **kwargs: Any) -> Matcher:
    """A matcher from its name (``"sift"``, ``"loftr"``) or the matcher itself.

    Args:
        matcher: a name of :data:`MATCHERS` or a :class:`Matcher`.
        **kwargs: the named matcher's arguments (e.g. ``weights=`` for LoFTR).

    Raises:
        ValueError: an unknown name.
    """
    if isinstance(matcher, Matcher):
        return matcher
    known = {"sift": SIFTMatcher, "loftr": LoFTRMatcher}
    if matcher not in known:
        raise ValueError(f"unknown matcher {matcher!r}; known matchers: {list(MATCHERS)} (or pass a gen2sm.matching.Matcher)")
    return known[matcher](**kwargs)
