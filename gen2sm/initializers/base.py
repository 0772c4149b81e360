r"""The initializer interface: something that proposes where the query's camera is, before the search.

An :class:`Initializer` looks at the prepared reference and query (:class:`gen2sm.images.View`:
look-at warped, model size) and the reference's elevation, and returns :class:`Proposal` s:
candidate query viewpoints (the looked-at camera's elevation and azimuth relative to the reference,
degrees, the API's convention; :mod:`gen2sm.geometry`), the roll about the optical axis it implies,
and a confidence in [0, 1]. When the two images do not determine the geometry it raises
:class:`InitializerRefused` with the reason, so a caller can count the pair as refused.
"""

from __future__ import annotations

import abc
import dataclasses
from typing import Any

__all__ = ["Proposal", "Initializer", "InitializerRefused"]


class InitializerRefused(ValueError):
    """The two images do not determine a pose for this initializer; the message says why."""


@dataclasses.dataclass(frozen=True)
class Proposal:
    """A proposed query viewpoint.

    Attributes:
        elevation: the query's looked-at camera elevation, degrees.
        azimuth: its azimuth relative to the reference, degrees in [0, 360).
        roll: the roll about the optical axis the proposal implies, degrees (0 for an upright camera).
        confidence: in [0, 1] (e.g. the share of matches that agree with it).
        info: what the initializer measured (match counts, inliers, ...).
    """

    elevation: float
    azimuth: float
    roll: float = 0.0
    confidence: float = 1.0
    info: dict = dataclasses.field(default_factory=dict)


class Initializer(abc.ABC):
    """Proposes starting viewpoints for a query (module docstring)."""

    #: the name configs and ``--method`` use
    name: str = "initializer"

    @abc.abstractmethod
    def propose(self, reference: Any, query: Any, reference_elevation: float) -> list[Proposal]:
        """Proposals for ``query`` given ``reference`` at ``reference_elevation`` degrees, best first.

        Raises:
            InitializerRefused: the images do not determine the geometry.
        """

    def config(self) -> dict:
        """The settings that identify this initializer."""
        return {"name": self.name}
