"""Elevation estimators: the camera elevation of a single image of an object.

``base.py`` (the :class:`ElevationEstimator` interface and :class:`ElevationEstimate`), and one file
per estimator: ``given.py`` (the user's number) and ``one2345.py`` (the One-2-3-45 procedure: the
backbone generates views at small known offsets and the elevation that best explains their feature
matches wins). Chosen with the ``elevation=`` config group (``elevation=one2345``).
"""

from gen2sm.elevation.base import ElevationEstimate, ElevationEstimator
from gen2sm.elevation.given import GivenElevation
from gen2sm.elevation.one2345 import One2345Elevation, fundamental_matrix, hypothesis_poses, sampson_distance

__all__ = [
    "ElevationEstimate", "ElevationEstimator", "GivenElevation", "One2345Elevation", "fundamental_matrix", "hypothesis_poses",
    "sampson_distance",
]
