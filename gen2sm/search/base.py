"""The search-strategy interface and its result type.

A :class:`SearchStrategy` minimises an objective over candidate viewpoints ``(elevation, azimuth)``
in degrees; it knows nothing about diffusion. What it needs of the objective is the
:class:`SearchObjective` protocol: the batched loss ``f(elevation[K], azimuth[K], d_radius[K] | None,
terms=None) -> loss[K]``, its gradients (``value_and_grad``), the number of terms of the sum
(``n_terms``), the denoiser rows spent so far (``rows``) and the objective of a stage
(``stage(purpose)``). A :class:`gen2sm.scores.base.Objective` implements it; any other callable is
adapted once at the strategy's boundary (:func:`as_search_objective`: autograd gradients, one term,
its own ``rows``/``n_terms``/``stage`` where it has them). Every evaluation is recorded in the
result's ``trace``, and ``rows`` counts the denoiser rows spent.

Strategies chain: the result of one is the ``init`` of the next (:class:`gen2sm.search.Chain`).
Each strategy declares its ``purpose`` ("search" or "refine") and runs on
``objective.stage(purpose)`` (e.g. the refine stage draws its own fixed noise).
"""

from __future__ import annotations

import dataclasses
from abc import ABC, abstractmethod
from collections.abc import Callable, Sequence
from typing import Any, Protocol, runtime_checkable

import torch

from gen2sm._checks import as_float_tensor, check_elevation, check_finite

__all__ = [
    "Bounds", "Candidate", "Evaluation", "SearchResult", "SearchStrategy", "SearchObjective", "Terms",
    "CallableObjective", "as_search_objective", "autograd_value_and_grad",
]

#: which terms of an objective's sum to evaluate: all (``None``), a slice, or indices
Terms = Sequence[int] | slice | torch.Tensor | None


@runtime_checkable
class SearchObjective(Protocol):
    """What a search strategy needs of an objective (structural: nothing to inherit).

    Attributes:
        n_terms: number of summands of the loss (e.g. intermediate views); ``terms=`` selects some.
        rows: denoiser rows spent so far (a strategy reports the difference).

    Optional: ``sgd_lr_scale`` (float, 1 when absent), the factor by which an SGD step's learning
    rate, stated for the official two-side loss, is scaled for this objective's loss
    (:class:`gen2sm.search.SGDRefine`); ``term_viewpoints`` (``(n_terms, 2)`` float64, each term's
    elevation and azimuth in degrees, e.g. the two-side score's intermediate viewpoints), which
    :class:`gen2sm.search.HalvingGridSearch` reads to take the views nearest a candidate first.
    """

    n_terms: int
    rows: int

    def __call__(self, elevation: Any, azimuth: Any, d_radius: Any = None, terms: Terms = None) -> torch.Tensor:
        """Loss of each candidate ``(K,)`` (degrees in, lower is better)."""
        ...

    def value_and_grad(
        self, elevation: Any, azimuth: Any, d_radius: Any = None, terms: Terms = None
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
        """Loss and its gradients with respect to elevation, azimuth and d_radius, each ``(K,)``."""
        ...

    def stage(self, purpose: str) -> SearchObjective:
        """The objective of a stage of this ``purpose`` (``"search"`` or ``"refine"``)."""
        ...


def azimuth_gap(a: float, b: float) -> float:
    """The unsigned angle between two azimuths in degrees, in ``[0, 180]`` (plain floats, for search bookkeeping;
    :func:`gen2sm.geometry.azimuth_difference` is the tensor version)."""
    return abs((float(a) - float(b) + 180.0) % 360.0 - 180.0)


def _leaf(x: Any) -> torch.Tensor:
    return as_float_tensor(x, "candidate", torch.float64).detach().reshape(-1).clone().requires_grad_(True)


def autograd_value_and_grad(
    fn: Callable[..., Any], elevation: Any, azimuth: Any, d_radius: Any = None, terms: Terms = None
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
    """Loss ``fn(el, az, dr, terms=terms)`` and its gradients by autograd (zeros where unused), float64 ``(K,)``."""
    el, az = _leaf(elevation), _leaf(azimuth)
    dr = _leaf(d_radius if d_radius is not None else torch.zeros_like(el))
    loss = torch.as_tensor(fn(el, az, dr, terms=terms))
    g = torch.autograd.grad(loss.sum(), [el, az, dr], allow_unused=True)
    grads = [torch.zeros_like(x) if gi is None else gi for gi, x in zip(g, (el, az, dr))]
    return loss.detach(), grads[0], grads[1], grads[2]


class CallableObjective:
    """A plain callable seen through the :class:`SearchObjective` protocol (what :func:`as_search_objective`
    makes of a function ``f(elevation, azimuth, d_radius, terms=...)``); the function is ``fn``."""

    def __init__(self, fn: Callable[..., Any]) -> None:
        self.fn = fn

    @property
    def rows(self) -> int:
        return int(getattr(self.fn, "rows", 0))

    @property
    def n_terms(self) -> int:
        return int(getattr(self.fn, "n_terms", 1))

    @property
    def sgd_lr_scale(self) -> float:
        return float(getattr(self.fn, "sgd_lr_scale", 1.0))

    @property
    def term_viewpoints(self) -> Any:
        """The callable's ``term_viewpoints`` (``(n_terms, 2)`` degrees) if it has them, else ``None``."""
        return getattr(self.fn, "term_viewpoints", None)

    def __call__(self, elevation: Any, azimuth: Any, d_radius: Any = None, terms: Terms = None) -> torch.Tensor:
        return self.fn(elevation, azimuth, d_radius, terms=terms)

    def value_and_grad(
        self, elevation: Any, azimuth: Any, d_radius: Any = None, terms: Terms = None
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
        grad = getattr(self.fn, "value_and_grad", None)
        if callable(grad):
            return grad(elevation, azimuth, d_radius, terms=terms)
        return autograd_value_and_grad(self.fn, elevation, azimuth, d_radius, terms)

    def stage(self, purpose: str) -> SearchObjective:
        stage = getattr(self.fn, "stage", None)
        return as_search_objective(stage(purpose)) if callable(stage) else self


def as_search_objective(objective: Any) -> SearchObjective:
    """``objective`` itself if it implements :class:`SearchObjective`, else an adapter around a callable.

    The adapter differentiates the callable by autograd and uses its ``rows``, ``n_terms``,
    ``value_and_grad`` and ``stage`` where it has them (0, 1, autograd and itself otherwise).

    Raises:
        ValueError: ``objective`` is not callable.
    """
    if isinstance(objective, SearchObjective):
        return objective
    if not callable(objective):
        raise ValueError(f"the objective must be callable as f(elevation, azimuth, d_radius, terms=...), got {type(objective).__name__}")
    return CallableObjective(objective)


@dataclasses.dataclass(frozen=True)
class Bounds:
    """Allowed elevations in degrees (azimuth is periodic and unbounded)."""

    elevation: tuple[float, float] = (-90.0, 90.0)

    def __post_init__(self) -> None:
        lo, hi = self.elevation
        check_elevation([lo, hi], "elevation bounds")
        if lo >= hi:
            raise ValueError(f"elevation bounds must satisfy lo < hi, got {self.elevation}")

    def clamp(self, elevation: torch.Tensor) -> torch.Tensor:
        """Elevation clamped into the bounds."""
        return elevation.clamp(self.elevation[0], self.elevation[1])


@dataclasses.dataclass(frozen=True)
class Candidate:
    """A viewpoint hypothesis: elevation and azimuth in degrees, radius delta (nuisance).

    ``elevation=None`` means "unknown": the first strategy then searches elevations without a
    prior (e.g. the grid scans its ``uninformed_elevations``); strategies that need a starting
    point raise.
    """

    elevation: float | None
    azimuth: float = 0.0
    d_radius: float = 0.0
    #: other promising ``(elevation, azimuth)`` viewpoints a previous stage found, best first (e.g.
    #: a near-symmetric object's second basin), which a refinement may also start from
    alternatives: tuple[tuple[float, float], ...] = ()
    #: ``(elevation, azimuth, confidence)`` viewpoints an initializer proposed (degrees; confidence in
    #: [0, 1]), best first, which a strategy that :attr:`~SearchStrategy.accepts_proposals` also
    #: evaluates (e.g. the grid adds them to its coarse candidates, :class:`gen2sm.initializers.Initializer`)
    proposals: tuple[tuple[float, float, float], ...] = ()

    def __post_init__(self) -> None:
        check_finite([self.azimuth, self.d_radius], "candidate")
        if self.elevation is not None:
            check_elevation(self.elevation, "candidate elevation")
        for p in self.proposals:
            if len(p) != 3:
                raise ValueError(f"a proposal is (elevation, azimuth, confidence), got {p!r}")
            check_finite(list(p), "proposal")
            check_elevation(p[0], "proposal elevation")
            if not 0.0 <= float(p[2]) <= 1.0:
                raise ValueError(f"a proposal's confidence must be in [0, 1], got {p[2]}")

    def require_elevation(self, strategy: str) -> float:
        """The elevation, raising if it is unknown."""
        if self.elevation is None:
            raise ValueError(f"{strategy} needs an initial elevation; put a grid or CMA-ES search before it")
        return float(self.elevation)


@dataclasses.dataclass(frozen=True)
class Evaluation:
    """One evaluated candidate: where, its loss, and which stage evaluated it."""

    stage: str
    elevation: float
    azimuth: float
    loss: float
    d_radius: float = 0.0

    def to_dict(self) -> dict[str, Any]:
        """JSON-serialisable form."""
        return dataclasses.asdict(self)


@dataclasses.dataclass
class SearchResult:
    """Outcome of a search: the chosen candidate, its loss, and everything evaluated on the way.

    Attributes:
        elevation, azimuth: chosen viewpoint, degrees (azimuth in [0, 360)).
        loss: the loss the strategy recorded for it (for ``sgd`` the pre-step loss of its last
            iteration, over that iteration's terms).
        trace: every evaluation, in order.
        rows: denoiser rows spent.
        d_radius: chosen radius delta (a nuisance parameter of refinement).
        alternatives: other promising viewpoints, best first (:attr:`Candidate.alternatives`).
    """

    elevation: float
    azimuth: float
    loss: float
    trace: list[Evaluation] = dataclasses.field(default_factory=list)
    rows: int = 0
    d_radius: float = 0.0
    alternatives: list[tuple[float, float]] = dataclasses.field(default_factory=list)

    @property
    def candidate(self) -> Candidate:
        """The chosen viewpoint as a :class:`Candidate` (with the alternatives)."""
        return Candidate(self.elevation, self.azimuth, self.d_radius, tuple(self.alternatives))


class SearchStrategy(ABC):
    """Interface of a search strategy (see the module docstring)."""

    #: which objective stage the strategy runs on (:meth:`SearchObjective.stage`): "search" or "refine"
    purpose: str = "search"
    #: whether the strategy calls ``value_and_grad`` (a score without pose gradients cannot run it;
    #: :attr:`gen2sm.scores.base.Score.differentiable`)
    uses_gradient: bool = False
    #: whether the strategy evaluates an initializer's :attr:`Candidate.proposals` (a strategy that
    #: does not would ignore them: :class:`gen2sm.Gen2SM` refuses an initializer before it)
    accepts_proposals: bool = False

    @abstractmethod
    def run(self, objective: SearchObjective, init: Candidate, bounds: Bounds = Bounds(), progress: bool = False) -> SearchResult:
        """Minimise ``objective`` starting from ``init`` within ``bounds``."""

    @staticmethod
    def stage_of(objective: Any, purpose: str) -> SearchObjective:
        """The stage of ``objective`` for ``purpose``, through the :class:`SearchObjective` protocol."""
        return as_search_objective(objective).stage(purpose)
