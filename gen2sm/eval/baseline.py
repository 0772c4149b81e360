"""An initializer run alone as the estimator: the baselines of ``gen2sm eval --method NAME``.

(It lives in ``eval``, above :mod:`gen2sm.estimator`, whose :class:`~gen2sm.PoseEstimate` it returns:
``initializers`` sits below the estimator, which imports it.)

:class:`InitializerEstimator` answers the calls ``gen2sm eval`` makes of a :class:`gen2sm.Gen2SM`
(:meth:`prepare_reference`, :meth:`estimate`, :meth:`licenses`, :meth:`identity`) with an
:class:`~gen2sm.initializers.Initializer`'s first proposal and no diffusion model: no backbone is
built, no denoiser row is spent (``rows`` is 0). The pose is the proposal's whole relative rotation
(:attr:`~gen2sm.initializers.Proposal.rotation`, the look-at warps undone by
:func:`~gen2sm.initializers.unwarped_rotation`), so a baseline is scored on the rotation it
estimates, roll included, not on a viewpoint read from it. A pair the initializer refuses gets a
:class:`gen2sm.PoseEstimate` with :attr:`~gen2sm.PoseEstimate.refused` set (the reason) and no pose,
which ``gen2sm eval`` writes as a miss (never skipped).
"""

from __future__ import annotations

import math
import time
from typing import Any

import torch

from gen2sm.estimator import PoseEstimate
from gen2sm.initializers.base import Initializer, InitializerRefused, unwarped_rotation

__all__ = ["InitializerEstimator", "ReferenceOnly"]


class ReferenceOnly:
    """What :meth:`InitializerEstimator.prepare_reference` keeps: the prepared reference view and its elevation."""

    def __init__(self, reference: Any, elevation: float) -> None:
        self.reference, self.elevation = reference, float(elevation)


class InitializerEstimator:
    """An initializer as the whole estimator (module docstring).

    Args:
        initializer: the :class:`~gen2sm.initializers.Initializer`.
        config: the composed configuration it was built from (kept for records).

    Raises:
        ValueError: not an initializer.
    """

    def __init__(self, initializer: Initializer, config: Any = None) -> None:
        if not isinstance(initializer, Initializer):
            raise ValueError(f"initializer must be an Initializer, got {type(initializer).__name__}")
        self.initializer, self.config = initializer, config

    def identity(self) -> dict:
        """The results header's ``model``: the initializer's settings."""
        return {"initializer": self.initializer.identity()}

    def licenses(self) -> dict[str, str]:
        """``{"initializer": ...}``: the licence of what it runs."""
        return {"initializer": self.initializer.license}

    def prepare_reference(self, view: Any) -> ReferenceOnly:
        """Keep the reference (nothing is generated). Its elevation is the view's, else 0 (it only labels
        the proposal's viewpoint: the rotation, which is scored, does not depend on it)."""
        return ReferenceOnly(view, 0.0 if view.elevation is None else float(view.elevation))

    def estimate(self, reference: ReferenceOnly, query: Any) -> PoseEstimate:
        """The pose of ``query`` relative to ``reference`` from the initializer's first proposal, or a refusal."""
        start = time.perf_counter()
        ref = reference.reference
        try:
            proposal = self.initializer.propose(ref, query, reference.elevation)[0]
        except InitializerRefused as exc:
            return PoseEstimate(math.nan, math.nan, torch.full((3, 3), math.nan, dtype=torch.float64), math.nan, reference.elevation,
                                [], 0, time.perf_counter() - start, licenses=self.licenses(),
                                initializer={"name": self.initializer.name, "refused": str(exc), "proposals": []}, refused=str(exc))
        if proposal.rotation is None:
            raise ValueError(f"initializer {self.initializer.name!r} proposes viewpoints without a rotation; it cannot be run alone")
        rotation = unwarped_rotation(proposal.rotation, ref, query)
        record = {"name": self.initializer.name, "refused": None,
                  "proposals": [{"elevation": proposal.elevation, "azimuth": proposal.azimuth, "roll": proposal.roll,
                                 "confidence": proposal.confidence, "info": _plain(proposal.info)}]}
        return PoseEstimate(proposal.elevation, proposal.azimuth, rotation, math.nan, reference.elevation, [], 0,
                            time.perf_counter() - start, roll=proposal.roll, licenses=self.licenses(), initializer=record)


def _plain(info: dict) -> dict:
    """``info`` with only JSON-friendly values."""
    return {k: v for k, v in info.items() if isinstance(v, (int, float, str, bool)) or v is None}
