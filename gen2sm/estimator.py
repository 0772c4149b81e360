"""``Gen2SM``: a backbone, a score and a search strategy assembled into a pose estimator.

Typical use::

    from gen2sm import Gen2SM, load_view

    est = Gen2SM.from_config("paper", overrides=["backbone=zero123_xl", "backbone.path=/weights/zero123-xl"])
    ref = est.prepare_reference(load_view("ref.png", elevation=30.0))   # N generations, once
    ref.save("ref_state")                                               # reusable by other processes
    pose = est.estimate(ref, load_view("query.png"))
    pose.elevation, pose.azimuth, pose.rotation                         # degrees, degrees, (3, 3)

The query's initial elevation (the centre of the official coarse elevation round) is the query
view's known elevation if it has one (``load_view(..., elevation=...)``); the official code
initialises it from an E2VG estimate, the paper from One-2-3-45. Without one, the grid scans a
fixed set of elevations instead (:class:`gen2sm.search.GridSearch`).
"""

from __future__ import annotations

import dataclasses
import os
import time
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

import torch
from tqdm.auto import tqdm

from gen2sm import geometry
from gen2sm._checks import check_elevation
from gen2sm.backbones.base import NovelViewBackbone
from gen2sm.images import View, load_view
from gen2sm.scores.base import Score
from gen2sm.scores.state import ReferenceState
from gen2sm.search.base import Bounds, Candidate, Evaluation, SearchStrategy

__all__ = ["Gen2SM", "PoseEstimate"]


@dataclasses.dataclass
class PoseEstimate:
    """The estimated viewpoint of a query relative to the reference.

    Attributes:
        elevation: query camera elevation, degrees (absolute).
        azimuth: query camera azimuth relative to the reference, degrees in [0, 360).
        rotation: ``(3, 3)`` float64, reference-camera → query-camera coordinates (OpenCV), look-at
            warps undone (:func:`gen2sm.geometry.relative_rotation`).
        score: the final strategy's loss for the returned candidate (lower is better).
        reference_elevation: the reference elevation used, degrees.
        trace: every candidate evaluated, in order.
        rows: denoiser rows spent on this query.
        seconds: wall-clock time of the estimate.
        d_radius: refined radius delta (a nuisance parameter).
    """

    elevation: float
    azimuth: float
    rotation: torch.Tensor
    score: float
    reference_elevation: float
    trace: list[Evaluation]
    rows: int
    seconds: float
    d_radius: float = 0.0

    def to_dict(self, trace: bool = False) -> dict[str, Any]:
        """JSON-serialisable form (the trace only if asked)."""
        out = {
            "elevation": self.elevation,
            "azimuth": self.azimuth,
            "rotation": self.rotation.tolist(),
            "score": self.score,
            "reference_elevation": self.reference_elevation,
            "rows": self.rows,
            "seconds": self.seconds,
            "evaluations": len(self.trace),
            "d_radius": self.d_radius,
        }
        if trace:
            out["trace"] = [e.to_dict() for e in self.trace]
        return out


class Gen2SM:
    """Pose estimator = backbone + score + search strategy.

    Args:
        backbone: the novel-view model.
        score: the score (e.g. :class:`gen2sm.scores.TwoSideScore`).
        search: the strategy (e.g. ``Chain([GridSearch(), SGDRefine()])``).
        bounds: allowed elevations.
        progress: show progress bars on long work.
        config: the composed configuration this estimator was built from, if any (kept for records).
    """

    def __init__(
        self,
        backbone: NovelViewBackbone,
        score: Score,
        search: SearchStrategy,
        bounds: Bounds = Bounds(),
        progress: bool = True,
        config: Any = None,
    ) -> None:
        if not isinstance(backbone, NovelViewBackbone):
            raise ValueError(f"backbone must be a NovelViewBackbone, got {type(backbone).__name__}")
        if not isinstance(score, Score):
            raise ValueError(f"score must be a Score, got {type(score).__name__}")
        if not isinstance(search, SearchStrategy):
            raise ValueError(f"search must be a SearchStrategy, got {type(search).__name__}")
        self.backbone, self.score, self.search, self.bounds = backbone, score, search, bounds
        self.progress, self.config = bool(progress), config

    @classmethod
    def from_config(
        cls,
        name_or_path: str | os.PathLike = "paper",
        overrides: Sequence[str] = (),
        extra_search_path: Sequence[str | os.PathLike] = (),
        backbone: NovelViewBackbone | None = None,
    ) -> Gen2SM:
        """Build an estimator from a preset name or a YAML file plus Hydra overrides.

        Example: ``Gen2SM.from_config("light", overrides=["backbone.mesh=duck"])``.
        See :mod:`gen2sm.config` for the layout and plugin mechanism.

        Args:
            backbone: an already built backbone to use instead of instantiating the config's (e.g.
                one loaded model shared by several estimators); the config's backbone node is then
                not instantiated.
        """
        from gen2sm.config import compose, instantiate_node

        cfg = compose(name_or_path, overrides, extra_search_path)
        if backbone is not None and not isinstance(backbone, NovelViewBackbone):
            raise ValueError(f"backbone must be a NovelViewBackbone, got {type(backbone).__name__}")
        backbone = backbone if backbone is not None else instantiate_node(cfg, "backbone", NovelViewBackbone)
        score = instantiate_node(cfg, "score", Score)
        search = instantiate_node(cfg, "search", SearchStrategy)
        lo, hi = cfg.get("bounds", {}).get("elevation", (-90.0, 90.0))
        return cls(backbone, score, search, Bounds((float(lo), float(hi))), bool(cfg.get("progress", True)), cfg)

    # -- reference ---------------------------------------------------------------------------------
    def prepare_reference(self, view: View | Any, elevation: float | None = None) -> ReferenceState:
        """Prepare a reference once (for the two-side score: generate the intermediate views).

        Args:
            view: a :class:`View`, or anything :func:`load_view` accepts.
            elevation: reference elevation in degrees; default ``view.elevation``.

        Raises:
            ValueError: the elevation is unknown or outside [-90, 90].
        """
        view = view if isinstance(view, View) else load_view(view)
        elevation = view.elevation if elevation is None else elevation
        if elevation is None:
            raise ValueError(
                f"the reference elevation of {view.name} is unknown; pass its elevation in degrees (elevation= in Python, --ref-elevation on the command line)"
            )
        check_elevation(elevation, "reference elevation")
        return self.score.prepare_reference(self.backbone, view, float(elevation), progress=self.progress)

    def _state(self, reference: ReferenceState | View | str | os.PathLike) -> ReferenceState:
        if isinstance(reference, ReferenceState):
            return reference
        if isinstance(reference, (str, os.PathLike)) and Path(reference).is_dir():
            return ReferenceState.load(reference)
        return self.prepare_reference(reference)

    # -- query -------------------------------------------------------------------------------------
    def estimate(self, reference: ReferenceState | View | str | os.PathLike, query: View | Any) -> PoseEstimate:
        """Estimate the query's viewpoint relative to the reference.

        Args:
            reference: a prepared :class:`ReferenceState`, its folder, or a reference view.
            query: a :class:`View`, or anything :func:`load_view` accepts.

        Returns:
            The :class:`PoseEstimate`.
        """
        state = self._state(reference)
        query = query if isinstance(query, View) else load_view(query)
        start = time.perf_counter()
        objective = self.score.objective(self.backbone, state, query)
        result = self.search.run(objective, Candidate(query.elevation, 0.0), self.bounds, progress=self.progress)
        rotation = geometry.relative_rotation(
            state.elevation, result.elevation, result.azimuth, state.reference.rect, query.rect
        )
        return PoseEstimate(
            elevation=result.elevation,
            azimuth=result.azimuth,
            rotation=rotation,
            score=result.loss,
            reference_elevation=state.elevation,
            trace=result.trace,
            rows=result.rows,
            seconds=time.perf_counter() - start,
            d_radius=result.d_radius,
        )

    def estimate_many(
        self, reference: ReferenceState | View | str | os.PathLike, queries: Iterable[View | Any]
    ) -> list[PoseEstimate]:
        """:meth:`estimate` for several queries against one reference (prepared once)."""
        state = self._state(reference)
        queries = list(queries)
        return [self.estimate(state, q) for q in tqdm(queries, desc="queries", disable=not self.progress)]
