"""``Gen2SM``: a backbone, a score and a search strategy assembled into a pose estimator.

Typical use::

    from gen2sm import Gen2SM, load_view

    est = Gen2SM.from_config("paper", overrides=["backbone=zero123_xl", "backbone.path=/weights/zero123-xl"])
    ref = est.prepare_reference(load_view("ref.png", elevation=30.0))   # N generations, once
    ref.save("ref_state")                                               # reusable by other processes
    pose = est.estimate(ref, load_view("query.png"))
    pose.elevation, pose.azimuth, pose.rotation                         # degrees, degrees, (3, 3)

**Elevations.** A view's known elevation (``load_view(..., elevation=...)``) is always used. An
unknown one comes from the estimator's elevation estimator (``elevation=`` config group,
:mod:`gen2sm.elevation`): with ``given`` (the default) a reference without an elevation is an
error and a query without one makes the grid scan a fixed set of elevations
(:class:`gen2sm.search.GridSearch`); with ``one2345`` both are estimated by the One-2-3-45
procedure, the query's as the centre of the official coarse elevation round. (The paper
initialises the query from One-2-3-45 too; the official code takes it from an E2VG estimate.)

**Several processes** (:meth:`Gen2SM.shard`, ``gen2sm estimate --devices N``): every rank runs the same
:meth:`Gen2SM.estimate` and the objectives it builds are wrapped in a
:class:`gen2sm.distributed.ShardedObjective`, so each search call's candidates (or, for fewer
candidates than ranks, its terms) are split over the ranks: the search, the roll search and the
final scoring at the returned pose. Not sharded, done on every rank alike: the reference's
preparation (each rank generates the same intermediate views, seeded; :meth:`Gen2SM.estimate`
checks that all ranks hold byte-identical reference tensors and refuses otherwise — pass a folder
from ``gen2sm prepare`` to generate once), an unknown elevation's estimate, the query's encoding,
and the search's own bookkeeping (every rank receives the same losses, hence takes the same steps).
Without :meth:`Gen2SM.shard` nothing is wrapped.
"""

from __future__ import annotations

import dataclasses
import inspect
import math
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
from gen2sm.elevation.base import ElevationEstimate, ElevationEstimator
from gen2sm.elevation.given import GivenElevation
from gen2sm.images import View, load_view
from gen2sm.initializers.base import Initializer, InitializerRefused
from gen2sm.masks.base import Masker
from gen2sm.scores.base import Score
from gen2sm.scores.state import ReferenceState
from gen2sm.search.base import Bounds, Candidate, Evaluation, SearchStrategy
from gen2sm.search.roll import RollSearch

__all__ = ["Gen2SM", "PoseEstimate"]


@dataclasses.dataclass
class PoseEstimate:
    """The estimated viewpoint of a query relative to the reference.

    Attributes:
        elevation: query camera elevation, degrees (absolute).
        azimuth: query camera azimuth relative to the reference, degrees in [0, 360).
        rotation: ``(3, 3)`` float64, reference-camera → query-camera coordinates (OpenCV), look-at
            warps undone (:func:`gen2sm.geometry.relative_rotation`).
        score: the score's loss **at the returned pose**, over all its terms (e.g. every
            intermediate view) with the search stage's fixed noise, so that scores compare across
            queries and candidates (lower is better); ``nan`` when the estimator does not score it
            (``Gen2SM(score_at_pose=False)``: the light and fast presets, which save those rows).
        search_loss: the loss the final strategy recorded for it (for ``sgd``: the pre-step loss of
            its last step, on that step's terms and with the refinement's noise).
        reference_elevation: the reference elevation used, degrees.
        trace: every candidate evaluated, in order.
        rows: denoiser rows spent on this query (the search's and the final scoring's, if any).
        seconds: wall-clock time of the estimate.
        d_radius: refined radius delta (a nuisance parameter).
        initial_elevation: the query elevation the search started from (given or estimated), or
            ``None`` (the grid's fixed scan).
        elevations: how each elevation was had: ``{"reference": {...}, "query": {...}}`` with the
            :class:`gen2sm.elevation.ElevationEstimate` fields (``method`` ``"view"`` when the view carried it).
        roll: the query camera's estimated roll about its optical axis, degrees (the convention of
            :meth:`gen2sm.data.synthetic.Renderer.render`; the query was scored as
            ``load_view(..., roll=-roll)``); 0 unless the roll search is on (:mod:`gen2sm.search.roll`).
        licenses: the licences of the models used, ``{"backbone": ..., "generator": ...}``
            (:meth:`Gen2SM.licenses`; several weights are non-commercial).
        initializer: what the initializer proposed, ``{"name", "proposals": [{elevation, azimuth,
            roll, confidence}], "refused": reason | None, "skipped_grid": bool}``; ``None`` without one.
        refused: why no pose was estimated (an initializer run alone that refused the pair:
            :class:`gen2sm.eval.baseline.InitializerEstimator`); then the elevation, azimuth and
            rotation are NaN. ``None`` for every estimate that has a pose.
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
    initial_elevation: float | None = None
    elevations: dict = dataclasses.field(default_factory=dict)
    search_loss: float | None = None
    roll: float = 0.0
    licenses: dict = dataclasses.field(default_factory=dict)
    initializer: dict | None = None
    refused: str | None = None

    def to_dict(self, trace: bool = False) -> dict[str, Any]:
        """JSON-serialisable form (the trace only if asked)."""
        if self.refused is not None:  # no pose: null (valid JSON) where the numbers are NaN
            return {"elevation": None, "azimuth": None, "rotation": None, "score": None, "search_loss": None,
                    "reference_elevation": self.reference_elevation, "rows": self.rows, "seconds": self.seconds, "evaluations": 0,
                    "refused": self.refused, "licenses": dict(self.licenses), "initializer": self.initializer}
        out = {
            "elevation": self.elevation,
            "azimuth": self.azimuth,
            "rotation": self.rotation.tolist(),
            "score": None if math.isnan(self.score) else self.score,  # not scored: null (valid JSON)
            "search_loss": self.search_loss,
            "reference_elevation": self.reference_elevation,
            "rows": self.rows,
            "seconds": self.seconds,
            "evaluations": len(self.trace),
            "d_radius": self.d_radius,
            "initial_elevation": self.initial_elevation,
            "elevations": self.elevations,
            "roll": self.roll,
            "licenses": dict(self.licenses),
            "initializer": self.initializer,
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
        elevation: the estimator of unknown elevations (default :class:`gen2sm.elevation.GivenElevation`:
            none are estimated; module docstring).
        upright: how the estimated viewpoints' roll is read into the rotation
            (:func:`gen2sm.geometry.camera_rotation`): ``"image"`` (the default: the original images
            are upright, exact for renders) or ``"looked_at"`` (the official reading, the paper
            preset's: the looked-at camera has no roll).
        roll: search the query's in-plane roll too (:class:`gen2sm.search.RollSearch`), or ``None``.
        score_at_pose: score the returned pose on every term (:attr:`PoseEstimate.score`): one
            candidate's full rows (``2 N M`` for the two-side score: 256 of the paper preset's ~9000
            per query, but 128 of the fast preset's ~450). ``False``: ``score`` is ``nan``.
        initializer: proposes starting viewpoints before the search (:mod:`gen2sm.initializers`,
            config group ``initializer``), which the search's first strategy evaluates beside its
            own candidates (:attr:`gen2sm.search.Candidate.proposals`); a refusal is recorded in
            :attr:`PoseEstimate.initializer` and the search runs as without it. ``None``: none.
        masker: the automatic masker of the images this estimator loads itself (``mask="auto"``,
            and an image with no alpha and no white background: :func:`gen2sm.images.load_view`;
            config group ``masker``). ``None``: :class:`gen2sm.masks.GrabCutMasker` with its defaults.
    """

    def __init__(
        self,
        backbone: NovelViewBackbone,
        score: Score,
        search: SearchStrategy,
        bounds: Bounds = Bounds(),
        progress: bool = True,
        config: Any = None,
        elevation: ElevationEstimator | None = None,
        upright: str = "image",
        roll: RollSearch | None = None,
        score_at_pose: bool = True,
        initializer: Initializer | None = None,
        masker: Masker | None = None,
    ) -> None:
        if not isinstance(backbone, NovelViewBackbone):
            raise ValueError(f"backbone must be a NovelViewBackbone, got {type(backbone).__name__}")
        if not isinstance(score, Score):
            raise ValueError(f"score must be a Score, got {type(score).__name__}")
        if not isinstance(search, SearchStrategy):
            raise ValueError(f"search must be a SearchStrategy, got {type(search).__name__}")
        if not score.differentiable and search.uses_gradient:
            raise ValueError(
                f"{type(score).__name__} has no gradient in the pose, but the search {type(search).__name__} uses gradients; "
                "use one without a gradient stage (e.g. Chain([GridSearch()]), search=grid)"
            )
        elevation = GivenElevation() if elevation is None else elevation
        if not isinstance(elevation, ElevationEstimator):
            raise ValueError(f"elevation must be an ElevationEstimator, got {type(elevation).__name__}")
        self.backbone, self.score, self.search, self.bounds = backbone, score, search, bounds
        if upright not in geometry.UPRIGHT_MODELS:
            raise ValueError(f"upright must be one of {geometry.UPRIGHT_MODELS}, got {upright!r}")
        if roll is not None and not isinstance(roll, RollSearch):
            raise ValueError(f"roll must be a RollSearch or None, got {type(roll).__name__}")
        self.progress, self.config, self.elevation = bool(progress), config, elevation
        self.upright, self.roll = upright, roll
        self.score_at_pose = bool(score_at_pose)
        if initializer is not None:
            if not isinstance(initializer, Initializer):
                raise ValueError(f"initializer must be an Initializer or None, got {type(initializer).__name__}")
            if not search.accepts_proposals:
                raise ValueError(
                    f"the search {type(search).__name__} does not evaluate an initializer's proposals (its first strategy must, "
                    "e.g. the grid: search=grid, grid_sgd or grid_trust); choose such a search or initializer=none"
                )
        self.initializer = initializer
        if masker is not None and not isinstance(masker, Masker):
            raise ValueError(f"masker must be a gen2sm.masks.Masker or None, got {type(masker).__name__}")
        self.masker = masker
        self.communicator: Any = None  # set by shard(): the ranks the search's candidates are split over

    @classmethod
    def from_config(
        cls,
        name_or_path: str | os.PathLike = "paper",
        overrides: Sequence[str] = (),
        extra_search_path: Sequence[str | os.PathLike] = (),
        backbone: NovelViewBackbone | None = None,
        masker: Masker | None = None,
    ) -> Gen2SM:
        """Build an estimator from a preset name or a YAML file plus Hydra overrides.

        Example: ``Gen2SM.from_config("light", overrides=["backbone.mesh=duck"])``.
        See :mod:`gen2sm.config` for the layout and plugin mechanism.

        Args:
            backbone: an already built backbone to use instead of instantiating the config's (e.g.
                one loaded model shared by several estimators); the config's backbone node is then
                not instantiated.
            masker: likewise, an already built masker instead of the config's ``masker`` node.
        """
        from gen2sm.config import compose, instantiate_node

        cfg = compose(name_or_path, overrides, extra_search_path)
        if backbone is not None and not isinstance(backbone, NovelViewBackbone):
            raise ValueError(f"backbone must be a NovelViewBackbone, got {type(backbone).__name__}")
        backbone = backbone if backbone is not None else instantiate_node(cfg, "backbone", NovelViewBackbone)
        score = instantiate_node(cfg, "score", Score)
        search = instantiate_node(cfg, "search", SearchStrategy)
        elevation = instantiate_node(cfg, "elevation", ElevationEstimator) if cfg.get("elevation") is not None else None
        roll = instantiate_node(cfg, "roll", RollSearch) if cfg.get("roll") else None
        initializer = instantiate_node(cfg, "initializer", Initializer) if cfg.get("initializer") else None
        if masker is None and cfg.get("masker"):
            masker = instantiate_node(cfg, "masker", Masker)
        default = {k: p.default for k, p in inspect.signature(cls.__init__).parameters.items()}  # a config may omit a knob
        lo, hi = cfg.get("bounds", {}).get("elevation", default["bounds"].elevation)
        return cls(backbone, score, search, Bounds((float(lo), float(hi))), bool(cfg.get("progress", default["progress"])), cfg,
                   elevation, upright=str(cfg.get("upright", default["upright"])), roll=roll,
                   score_at_pose=bool(cfg.get("score_at_pose", default["score_at_pose"])), initializer=initializer,
                   masker=masker)

    def shard(self, communicator: Any) -> Gen2SM:
        """Split the candidate evaluations of every :meth:`estimate` over the ranks of ``communicator``.

        Every rank must run the same estimates (same reference, same queries, in the same order):
        the objectives are wrapped in :class:`gen2sm.distributed.ShardedObjective` and all ranks
        return the same :class:`PoseEstimate` (module docstring for what is not sharded). Call it on
        every rank at the same point (with NCCL it creates a gloo group, a collective call).

        Args:
            communicator: a launched Lightning Fabric or a :class:`gen2sm.distributed.Communicator`;
                ``None`` turns sharding off. A world of one process wraps nothing.

        Returns:
            ``self``.

        Raises:
            ValueError: not a communicator, or one with a world size below 1 or a rank out of range.
        """
        if communicator is None:
            self.communicator = None
            return self
        from gen2sm.distributed import as_communicator

        comm = as_communicator(communicator)
        self.communicator = comm if comm.world_size > 1 else None
        return self

    def _sharded(self, objective: Any) -> Any:
        """``objective``, wrapped in a :class:`gen2sm.distributed.ShardedObjective` when sharding (:meth:`shard`)."""
        if self.communicator is None:
            return objective
        from gen2sm.distributed import ShardedObjective

        return ShardedObjective(objective, self.communicator)

    def licenses(self) -> dict[str, str]:
        """The licences of the models this estimator uses: ``{"backbone": ...}``, plus ``"generator"``
        for a score with intermediate views (:attr:`gen2sm.scores.base.Score.uses_generator`)."""
        out = {"backbone": str(self.backbone.capabilities.license)}
        generator = getattr(self.score, "generator", None) if self.score.uses_generator else None
        if generator is not None:
            out["generator"] = generator.license_with(self.backbone)
        return out

    # -- elevation ---------------------------------------------------------------------------------
    def estimate_elevation(self, view: View | Any) -> ElevationEstimate:
        """The elevation of a view's (looked-at) camera by this estimator's elevation estimator.

        The view's own elevation is ignored here (this *is* the estimate); see the module docstring
        for when :meth:`prepare_reference` and :meth:`estimate` call it.

        Raises:
            ValueError: the estimator cannot estimate (``given``) and the view has no elevation.
        """
        view = view if isinstance(view, View) else load_view(view, masker=self.masker)
        if not self.elevation.estimates:
            return self.elevation.estimate(self.backbone, view, progress=self.progress)
        return self.elevation.estimate(self.backbone, view.with_elevation(None), progress=self.progress)

    def _elevation_of(self, view: View, role: str) -> ElevationEstimate | None:
        """The elevation used for ``view`` (its own, else estimated, else ``None`` for a query with ``given``)."""
        if view.elevation is not None:
            return ElevationEstimate(float(view.elevation), "view")
        if not self.elevation.estimates:
            try:
                return self.elevation.estimate(self.backbone, view)  # a configured fixed elevation
            except ValueError:
                if role == "query":
                    return None  # the grid scans its fixed elevations
                raise
        found = self.elevation.estimate(self.backbone, view, progress=self.progress)
        check_elevation(found.elevation, f"estimated {role} elevation")
        return found

    # -- reference ---------------------------------------------------------------------------------
    def prepare_reference(self, view: View | Any, elevation: float | None = None) -> ReferenceState:
        """Prepare a reference once (for the two-side score: generate the intermediate views).

        Args:
            view: a :class:`View`, or anything :func:`load_view` accepts.
            elevation: reference elevation in degrees; default ``view.elevation``, else the elevation
                estimator's estimate (recorded in ``state.info["elevation"]``).

        Raises:
            ValueError: the elevation is unknown and the estimator is ``given``, or it is outside [-90, 90].
        """
        view = view if isinstance(view, View) else load_view(view, masker=self.masker)
        if elevation is not None:
            check_elevation(elevation, "reference elevation")
            view = view.with_elevation(float(elevation))
        try:
            found = self._elevation_of(view, "reference")
        except ValueError as exc:
            raise ValueError(f"reference: {exc}") from exc
        assert found is not None  # a reference always gets one (or the call raised)
        state = self.score.prepare_reference(self.backbone, view, float(found.elevation), progress=self.progress)
        state.info["elevation"] = found.to_dict()
        return state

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
        if self.communicator is not None:  # every rank must score against the same intermediate views
            from gen2sm.distributed import check_same_on_all_ranks

            check_same_on_all_ranks(state.tensors, self.communicator, "reference state", extra=state.elevation)
        query = query if isinstance(query, View) else load_view(query, masker=self.masker)
        start = time.perf_counter()
        found = self._elevation_of(query, "query")
        initial = None if found is None else float(found.elevation)
        init, proposed = self._proposals(state, query, initial)
        if self.roll is None:
            objective = self._sharded(self.score.objective(self.backbone, state, query))
            result = self.search.run(objective, init, self.bounds, progress=self.progress)
            deroll = 0.0
        else:
            result = self.roll.run(lambda rho: self._sharded(self.score.objective(self.backbone, state, query.rolled(rho))),
                                   self.search, init, self.bounds, progress=self.progress)
            deroll = result.roll
            query = query.rolled(deroll)
            objective = self._sharded(self.score.objective(self.backbone, state, query))
        rows0 = objective.rows
        score_at_pose = math.nan
        if self.score_at_pose:
            with torch.no_grad():  # the score at the returned pose, on every term, with the search stage's noise
                final = objective(torch.tensor([result.elevation], dtype=torch.float64),
                                  torch.tensor([result.azimuth], dtype=torch.float64), torch.tensor([result.d_radius], dtype=torch.float64))
            score_at_pose = float(torch.as_tensor(final).reshape(-1)[0])
        rotation = geometry.relative_rotation(
            state.elevation, result.elevation, result.azimuth, state.reference.rect, query.rect, upright=self.upright,
            query_roll=query.roll, reference_roll=state.reference.roll,
        )
        return PoseEstimate(
            elevation=result.elevation,
            azimuth=result.azimuth,
            rotation=rotation,
            score=score_at_pose,
            reference_elevation=state.elevation,
            trace=result.trace,
            rows=result.rows + (objective.rows - rows0),
            seconds=time.perf_counter() - start,
            d_radius=result.d_radius,
            initial_elevation=initial,
            elevations={"reference": dict(state.info.get("elevation") or {"elevation": state.elevation, "method": "view"}),
                        "query": None if found is None else found.to_dict()},
            search_loss=result.loss,
            roll=-deroll if deroll else 0.0,
            licenses=self.licenses(),
            initializer=None if proposed is None else {**proposed, "skipped_grid": any(e.stage == "grid:proposal" for e in result.trace)},
        )

    def _proposals(self, state: ReferenceState, query: View, initial: float | None) -> tuple[Candidate, dict | None]:
        """The search's start: ``Candidate(initial, 0)`` with the initializer's proposals, and what it proposed
        (``None`` without an initializer; a refusal is recorded and the search runs as without one)."""
        if self.initializer is None:
            return Candidate(initial, 0.0), None
        try:
            proposals = self.initializer.propose(state.reference, query, state.elevation)
            refused = None
        except InitializerRefused as exc:
            proposals, refused = [], str(exc)
        record = {"name": self.initializer.name, "refused": refused,
                  "proposals": [{"elevation": p.elevation, "azimuth": p.azimuth, "roll": p.roll, "confidence": p.confidence}
                                for p in proposals]}
        return Candidate(initial, 0.0, proposals=tuple((p.elevation, p.azimuth, p.confidence) for p in proposals)), record

    def estimate_many(
        self, reference: ReferenceState | View | str | os.PathLike, queries: Iterable[View | Any]
    ) -> list[PoseEstimate]:
        """:meth:`estimate` for several queries against one reference (prepared once)."""
        state = self._state(reference)
        queries = list(queries)
        return [self.estimate(state, q) for q in tqdm(queries, desc="queries", disable=not self.progress)]
