"""Chain strategies: the result of one is the initial candidate of the next (grid ▸ sgd by default)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

from gen2sm.search.base import Bounds, Candidate, SearchObjective, SearchResult, SearchStrategy

__all__ = ["Chain"]


class Chain(SearchStrategy):
    """Run ``strategies`` in order; the trace and row counts are concatenated.

    Each strategy receives the objective stage matching its ``purpose`` (see
    :meth:`SearchStrategy.stage_of`). The chain's result is the last strategy's candidate and loss.

    Args:
        strategies: the strategies in order, e.g. ``[GridSearch(), SGDRefine()]``, or a mapping
            ``{name: strategy}`` (the form configs use, so ``search.strategies.sgd.lr=...`` works).
    """

    purpose = "search"

    def __init__(self, strategies: Sequence[SearchStrategy] | Mapping[str, SearchStrategy]) -> None:
        strategies = list(strategies.values()) if isinstance(strategies, Mapping) else list(strategies)
        if not strategies:
            raise ValueError("a search chain needs at least one strategy")
        for s in strategies:
            if not isinstance(s, SearchStrategy):
                raise ValueError(f"chain members must be SearchStrategy instances, got {type(s).__name__}")
        self.strategies = strategies

    @property
    def uses_gradient(self) -> bool:  # type: ignore[override]
        """Whether any member calls ``value_and_grad``."""
        return any(s.uses_gradient for s in self.strategies)

    @property
    def accepts_proposals(self) -> bool:  # type: ignore[override]
        """Whether the first member evaluates an initializer's proposals (the later ones start from its result)."""
        return self.strategies[0].accepts_proposals

    def run(self, objective: SearchObjective | Any, init: Candidate, bounds: Bounds = Bounds(), progress: bool = False) -> SearchResult:
        trace, rows, result = [], 0, None
        current = init
        for strategy in self.strategies:
            result = strategy.run(objective, current, bounds, progress=progress)
            trace += result.trace
            rows += result.rows
            current = result.candidate
        assert result is not None
        return SearchResult(result.elevation, result.azimuth, result.loss, trace, rows, result.d_radius)
