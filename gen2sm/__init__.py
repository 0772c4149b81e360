"""gen2sm — generalizable single-view object pose estimation by two-side generating and matching.

Public API::

    from gen2sm import Gen2SM, PoseEstimate, View, load_view, ReferenceState

See :class:`Gen2SM` and the README. Conventions (frames, units, signs) are in :mod:`gen2sm.geometry`.
"""

from gen2sm.estimator import Gen2SM, PoseEstimate
from gen2sm.images import View, load_view
from gen2sm.scores.state import ReferenceState

def _version() -> str:
    """The installed distribution's version (its metadata), or ``"0+unknown"`` for a source tree that was never installed."""
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("gen2sm")
    except PackageNotFoundError:
        return "0+unknown"


__version__ = _version()

__all__ = ["Gen2SM", "PoseEstimate", "ReferenceState", "View", "load_view", "__version__"]
