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

import numpy as np
import torch

__all__ = ["Proposal", "Initializer", "InitializerRefused", "look_at_turn", "proposal_from_rotation", "unwarped_rotation"]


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
        rotation: the looked-at query camera's rotation relative to the looked-at reference camera,
            ``x_q = R x_r`` (OpenCV, ``(3, 3)`` nested tuples), when the initializer estimates it
            whole (``gen2sm eval --method`` reads the pose from it: :func:`unwarped_rotation`);
            ``None`` when it proposes a viewpoint only.
    """

    elevation: float
    azimuth: float
    roll: float = 0.0
    confidence: float = 1.0
    info: dict = dataclasses.field(default_factory=dict)
    rotation: tuple | None = None


def proposal_from_rotation(R_w: Any, reference_elevation: float, confidence: float, info: dict) -> Proposal:
    r"""The proposal of a relative rotation ``R_w`` of the looked-at cameras (``x_q = R_w x_r``, OpenCV).

    The looked-at reference camera is at ``(θ_r, 0)`` without roll (the frame the search works in), so
    the looked-at query camera's rotation is :math:`R_q = R_w R(\theta_r, 0)`, read as a viewpoint
    (:func:`gen2sm.geometry.rotation_to_viewpoint`) and the roll about the optical axis left over
    (:math:`R_q = R_z(\text{roll}) R(\theta_q, \phi_q)`).
    """
    from gen2sm import geometry

    R_w = np.asarray(R_w, dtype=np.float64)
    R_r = geometry.viewpoint_to_rotation(float(reference_elevation), 0.0).numpy()
    R_q = torch.from_numpy(R_w @ R_r)
    el, az = (float(v) for v in geometry.rotation_to_viewpoint(R_q))
    upright = geometry.viewpoint_to_rotation(el, az).numpy()
    Rz = R_q.numpy() @ upright.T
    roll = float(np.degrees(np.arctan2(Rz[1, 0], Rz[0, 0])))
    return Proposal(el, az % 360.0, roll, float(confidence), info, tuple(tuple(float(v) for v in row) for row in R_w))


def look_at_turn(view: Any) -> torch.Tensor:
    """``T = rect R_z(roll)``, ``(3, 3)`` float64: how a view's look-at warp turned its camera, ``x_warp = T x_orig``
    (:attr:`gen2sm.images.View.rect` and ``roll``)."""
    from gen2sm import geometry

    rect = torch.as_tensor(view.rect, dtype=torch.float64)
    roll = float(getattr(view, "roll", 0.0) or 0.0)
    return rect @ geometry.rotation_z(roll).double() if roll else rect


def unwarped_rotation(R_w: Any, reference: Any, query: Any) -> torch.Tensor:
    r"""The rotation from the original reference camera to the original query camera, ``(3, 3)`` float64.

    Each :class:`gen2sm.images.View` was turned by its look-at warp, ``x_warp = rect R_z(roll) x_orig``
    (:attr:`gen2sm.images.View.rect` and ``roll``), so :math:`R = (R_{rect,q} R_z(\rho_q))^\top R_w
    R_{rect,r} R_z(\rho_r)` (:func:`look_at_turn`).
    """
    return look_at_turn(query).T @ torch.as_tensor(np.asarray(R_w, dtype=np.float64)) @ look_at_turn(reference)


class Initializer(abc.ABC):
    """Proposes starting viewpoints for a query (module docstring)."""

    #: the name configs and ``--method`` use
    name: str = "initializer"
    #: the licence of the weights it runs (results headers and :meth:`gen2sm.Gen2SM.licenses`)
    license: str = "n/a (no weights)"

    @abc.abstractmethod
    def propose(self, reference: Any, query: Any, reference_elevation: float) -> list[Proposal]:
        """Proposals for ``query`` given ``reference`` at ``reference_elevation`` degrees, best first.

        Raises:
            InitializerRefused: the images do not determine the geometry.
        """

    def identity(self) -> dict:
        """The settings that identify this initializer (JSON-serialisable; recorded in results)."""
        return {"name": self.name}
