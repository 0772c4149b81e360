"""Feature matchers between two images (used by the One-2-3-45 elevation estimator and the essential initializer).

``base.py`` (the :class:`Matcher` interface, :class:`Matches`), and one file per matcher:
``sift.py`` (OpenCV SIFT + Lowe's ratio test, no weights, the default), ``loftr.py`` (kornia's
LoFTR from a local weights file), ``flow.py`` (dense forward–backward consistent optical flow, no
weights) and ``union.py`` (several matchers' matches together). Each matcher is an option of the
``matcher`` config group (``gen2sm/configs/matcher/``, its settings there), the one registry
:func:`build_matcher` builds from by name (:data:`MATCHERS`); ``"a+b"`` is the union of ``a`` and
``b``. The elevation estimator and the essential initializer name theirs in their settings
(``elevation.matcher=loftr``, ``initializer.matcher=sift+flow``).
"""

from typing import Any

from gen2sm.matching.base import MATCHERS, Matcher, Matches
from gen2sm.matching.flow import FlowMatcher
from gen2sm.matching.loftr import LoFTRMatcher
from gen2sm.matching.sift import SIFTMatcher
from gen2sm.matching.union import UnionMatcher
from gen2sm.registry import build

__all__ = ["MATCHERS", "Matcher", "Matches", "build_matcher", "FlowMatcher", "LoFTRMatcher", "SIFTMatcher", "UnionMatcher"]


def build_matcher(matcher: Matcher | str, **kwargs: Any) -> Matcher:
    """A matcher from its name (``"sift"``, ``"loftr"``, ``"flow"``, or ``"a+b"``: the union) or the matcher itself.

    Args:
        matcher: a name of :data:`MATCHERS` (an option of the ``matcher`` config group, built with
            its settings there), names joined by ``+``, or a :class:`Matcher`.
        **kwargs: the named matcher's arguments, over its config's settings (e.g. ``weights=`` for
            LoFTR); for a union, one mapping of arguments per part, keyed by its name (``loftr={"weights": FILE}``).

    Raises:
        ValueError: an unknown name, or a union's arguments for a part it does not have.

    Example:
        >>> build_matcher("sift+flow", flow={"min_coverage": 0.3}).name
        'sift+flow'
    """
    if isinstance(matcher, Matcher):
        return matcher
    if isinstance(matcher, str) and "+" in matcher:
        parts = matcher.split("+")
        extra = sorted(set(kwargs) - set(parts))
        if extra or not all(isinstance(v, dict) for v in kwargs.values()):
            raise ValueError(f"the options of the union {matcher!r} are one mapping per part, keyed by {parts}; got {sorted(kwargs)}")
        return UnionMatcher([build_matcher(part, **kwargs.get(part, {})) for part in parts])
    if matcher not in MATCHERS:
        raise ValueError(f"unknown matcher {matcher!r}; known matchers: {list(MATCHERS)} or names joined by '+' "
                         f"(or pass a gen2sm.matching.Matcher)")
    return build("matcher", matcher, Matcher, **kwargs)
