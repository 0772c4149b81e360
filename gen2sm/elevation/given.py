"""``given``: the elevation the user knows, passed on as it is (no estimation)."""

from __future__ import annotations

from typing import Any

from gen2sm._checks import check_elevation
from gen2sm.elevation.base import ElevationEstimate, ElevationEstimator

__all__ = ["GivenElevation"]


class GivenElevation(ElevationEstimator):
    """The elevation of the view (``View.elevation``), or a fixed number.

    Args:
        elevation: a fixed elevation in degrees for every image, or ``None`` to require each view's own.

    Raises (from :meth:`estimate`):
        ValueError: neither the view nor the config has an elevation.
    """

    name = "given"
    estimates = False

    def __init__(self, elevation: float | None = None) -> None:
        if elevation is not None:
            check_elevation(elevation, "elevation.elevation")
        self.elevation = None if elevation is None else float(elevation)

    def identity(self) -> dict:
        return {"name": self.name, "elevation": self.elevation}

    def estimate(self, backbone: Any, view: Any, progress: bool = False) -> ElevationEstimate:
        """The view's elevation, else the configured one (no estimation)."""
        value = view.elevation if view.elevation is not None else self.elevation
        if value is None:
            raise ValueError(
                f"the elevation of {view.name} is unknown; pass it in degrees (elevation= in Python, --ref-elevation / "
                "--query-elevation on the command line), or estimate it with the override elevation=one2345"
            )
        return ElevationEstimate(float(value), self.name, {"source": "view" if view.elevation is not None else "config"})
