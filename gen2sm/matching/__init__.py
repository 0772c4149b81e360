"""Feature matchers between two images (used by the One-2-3-45 elevation estimator and the essential initializer).

``base.py`` (the :class:`Matcher` interface, :class:`Matches`), and one file per matcher:
``sift.py`` (OpenCV SIFT + Lowe's ratio test, no weights, the default), ``loftr.py`` (kornia's
LoFTR from a local weights file), ``flow.py`` (dense forward–backward consistent optical flow, no
weights) and ``union.py`` (several matchers' matches together). :func:`build_matcher` makes one
from its name; ``"a+b"`` is the union of ``a`` and ``b``.
"""

from typing import Any

from gen2sm.matching.base import MATCHERS, Matcher, Matches
from gen2sm.matching.flow import FlowMatcher
from gen2sm.matching.loftr import LoFTRMatcher
from gen2sm.matching.sift import SIFTMatcher
from gen2sm.matching.union import UnionMatcher

__all__ = ["MATCHERS", "Matcher", "Matches", "build_matcher", "FlowMatcher", "LoFTRMatcher", "SIFTMatcher", "UnionMatcher"]


def build_matcher(matcher: Matcher | str, **kwargs: Any) -> Matcher:
    """A matcher from its name (``"sift"``, ``"loftr"``, ``"flow"``, or ``"a+b"``: the union) or the matcher itself.

    Args:
        matcher: a name of :data:`MATCHERS`, names joined by ``+``, or a :class:`Matcher`.
        **kwargs: the named matcher's arguments (e.g. ``weights=`` for LoFTR); for a union, one
            mapping of arguments per part, keyed by its name (``loftr={"weights": FILE}``).

    Raises:
        ValueError: an unknown name, or a union's arguments for a part it does not have.

    Example:
        >>> build_matcher("sift+flow", flow={"min_coverage": 0.3}).name
        'sift+flow'
    """
    if isinstance(matcher, Matcher):
        return matcher
    known = {"sift": SIFTMatcher, "loftr": LoFTRMatcher, "flow": FlowMatcher}
    if isinstance(matcher, str) and "+" in matcher:
        parts = matcher.split("+")
        extra = sorted(set(kwargs) - set(parts))
        if extra or not all(isinstance(v, dict) for v in kwargs.values()):
            raise ValueError(f"the options of the union {matcher!r} are one mapping per part, keyed by {parts}; got {sorted(kwargs)}")
        return UnionMatcher([build_matcher(part, **kwargs.get(part, {})) for part in parts])
    if matcher not in known:
        raise ValueError(f"unknown matcher {matcher!r}; known matchers: {list(MATCHERS)} or names joined by '+' "
                         f"(or pass a gen2sm.matching.Matcher)")
    return known[matcher](**kwargs)
