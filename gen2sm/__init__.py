"""gen2sm — generalizable single-view object pose estimation by two-side generating and matching.

Public API::

    from gen2sm import Gen2SM, PoseEstimate, View, load_view, ReferenceState

See :class:`Gen2SM` and the README. Conventions (frames, units, signs) are in :mod:`gen2sm.geometry`.
"""

from gen2sm.estimator import Gen2SM, PoseEstimate
from gen2sm.images import View, load_view
from gen2sm.scores.state import ReferenceState

__version__ = "0.1.0"

__all__ = ["Gen2SM", "PoseEstimate", "ReferenceState", "View", "load_view", "__version__"]
