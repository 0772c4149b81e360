"""The elevation-estimator interface.

An estimator returns the elevation (degrees above the object's horizontal plane, in [-90, 90]) of
the camera of one prepared image (:class:`gen2sm.images.View`), the **looked-at** camera as
everywhere in gen2sm (the camera turned to look at the object's box centre by the look-at warp).
:class:`gen2sm.Gen2SM` calls its estimator for the reference when no elevation is given, and for the
query's starting elevation when the query has none.
"""

from __future__ import annotations

import dataclasses
from abc import ABC, abstractmethod
from typing import Any

__all__ = ["ElevationEstimate", "ElevationEstimator"]


@dataclasses.dataclass
class ElevationEstimate:
    """An estimated (or given) elevation.

    Attributes:
        elevation: degrees, in [-90, 90].
        method: the estimator's name (``"given"``, ``"one2345"``).
        details: JSON-serialisable diagnostics (e.g. the error of every elevation tried, match counts).
        seconds: wall-clock time of the estimate.
    """

    elevation: float
    method: str
    details: dict = dataclasses.field(default_factory=dict)
    seconds: float = 0.0

    def to_dict(self) -> dict[str, Any]:
        """JSON-serialisable form."""
        return {"elevation": self.elevation, "method": self.method, "seconds": self.seconds, **self.details}


class ElevationEstimator(ABC):
    """Interface of an elevation estimator (module docstring).

    Attributes:
        name: the estimator's config name.
        estimates: whether it can estimate an unknown elevation (``False`` for ``given``, which only
            passes on a number the user gave).
    """

    name: str = "elevation"
    estimates: bool = True

    @abstractmethod
    def estimate(self, backbone: Any, view: Any, progress: bool = False) -> ElevationEstimate:
        """The elevation of ``view``'s camera.

        Args:
            backbone: the :class:`gen2sm.backbones.NovelViewBackbone` (estimators that generate views use it).
            view: a :class:`gen2sm.images.View`.
            progress: show progress bars on long work.

        Raises:
            ValueError: the elevation cannot be had (e.g. ``given`` without a number).
        """

    def identity(self) -> dict:
        """The settings that identify this estimator (JSON-serialisable; recorded in results)."""
        return {"name": self.name}
