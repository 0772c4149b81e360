r"""In-plane rotation of the query: a coarse roll grid, then a joint refinement of roll and viewpoint.

A viewpoint ``(elevation, azimuth)`` describes an upright camera; a query taken with its camera
turned about the optical axis (a roll :math:`\psi`) is a different image of the same viewpoint, and
a Zero123-style model, which knows no roll, cannot explain it. The roll is therefore undone on the
**query image** before it is scored: a candidate roll :math:`\rho` prepares the query again with
``load_view(..., roll=ρ)`` (:meth:`gen2sm.images.View.rolled`: the original image turned about its
principal point, then framed again), so :math:`\rho = -\psi` gives the upright image. Each candidate
roll is its own objective (the query encoded again; the reference's intermediate views are shared,
and every objective draws the same fixed noise, so losses compare across rolls).

:class:`RollSearch` drives a viewpoint search over rolls:

1. **coarse roll grid**: for each :math:`\rho` in ``range`` by ``step`` the *first* strategy of the
   viewpoint search (the grid) runs on the query rolled by :math:`\rho`; the roll with the lowest
   loss wins;
2. a **joint CMA-ES** over (elevation, azimuth, roll) from that start (``iterations`` generations
   of ``popsize``, each candidate its own rolled query): near the poles a roll and an azimuth
   change look alike, so they are refined together, not one after the other;
3. the **rest of the viewpoint search** (the refinement) on the query at the chosen roll.

The estimated query roll is :math:`\psi = -\rho` (:attr:`gen2sm.estimator.PoseEstimate.roll`, in
:meth:`gen2sm.data.synthetic.Renderer.render`'s convention), and the returned rotation includes it
(:func:`gen2sm.geometry.relative_rotation`). Off by default (``roll=grid`` turns it on): it
multiplies the grid's rows by the number of coarse rolls and adds ``iterations × popsize``
candidates.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import Any

import numpy as np
import torch

from tqdm.auto import tqdm

from gen2sm._checks import check_finite, check_positive_int
from gen2sm.search.base import Bounds, Candidate, Evaluation, SearchObjective, SearchResult, SearchStrategy
from gen2sm.search.chain import Chain

__all__ = ["RollSearch", "RollResult"]


@dataclasses.dataclass
class RollResult(SearchResult):
    """A :class:`SearchResult` with the chosen de-roll ``roll`` (degrees) of the query image."""

    roll: float = 0.0


class RollSearch:
    """Search the query's in-plane roll around a viewpoint search (module docstring).

    Args:
        range: ``(lo, hi)`` de-roll degrees of the coarse grid (inclusive); the estimated query roll
            is the negative.
        step: spacing of the coarse grid, degrees.
        iterations, popsize, sigma: the joint CMA-ES over (elevation, azimuth, roll) that follows
            the coarse grid (``iterations=0`` skips it).
        seed: the CMA-ES seed (a positive integer).
        keep: how many of the best coarse rolls the joint CMA-ES starts from (the best end wins):
            near the poles a wrong roll with a compensating azimuth may win the coarse grid.
    """

    def __init__(self, range: tuple[float, float] | list[float] = (-45.0, 45.0), step: float = 15.0,
                 iterations: int = 8, popsize: int = 12, sigma: float = 5.0, seed: int = 1, keep: int = 1) -> None:
        lo, hi = (float(v) for v in range)
        check_finite([lo, hi, step, sigma], "roll search settings")
        if not lo <= hi:
            raise ValueError(f"roll range must satisfy lo <= hi, got {range}")
        if not step > 0:
            raise ValueError(f"step must be positive, got {step}")
        if isinstance(iterations, bool) or not isinstance(iterations, int) or iterations < 0:
            raise ValueError(f"iterations must be an integer >= 0, got {iterations!r}")
        if not sigma > 0:
            raise ValueError(f"sigma must be positive, got {sigma}")
        self.range, self.step, self.iterations, self.sigma = (lo, hi), float(step), iterations, float(sigma)
        self.popsize = check_positive_int(popsize, "popsize", integral_floats=False)
        self.seed = check_positive_int(seed, "seed", integral_floats=False)
        self.keep = check_positive_int(keep, "keep", integral_floats=False)

    @property
    def coarse_rolls(self) -> list[float]:
        """The coarse de-roll grid, degrees."""
        lo, hi = self.range
        n = int(np.floor((hi - lo) / self.step + 1e-9)) + 1
        return [lo + i * self.step for i in range(n)]

    def run(self, objective_for: Callable[[float], SearchObjective | Any], search: SearchStrategy, init: Candidate,
            bounds: Bounds = Bounds(), progress: bool = False) -> RollResult:
        """Run ``search`` over the rolls; ``objective_for(ρ)`` is the objective of the query de-rolled by ``ρ``.

        The first strategy of a :class:`~gen2sm.search.Chain` is the coarse stage, the rest the
        refinement; any other strategy is used whole for both.
        """
        strategies = search.strategies if isinstance(search, Chain) else [search]
        coarse = strategies[0]
        rest = Chain(strategies[1:]) if len(strategies) > 1 else None
        rows = 0
        trace: list[Evaluation] = []

        def tagged(prefix: str, evaluations: list[Evaluation]) -> list[Evaluation]:
            return [Evaluation(f"{prefix}:{e.stage}", e.elevation, e.azimuth, e.loss, e.d_radius) for e in evaluations]

        # 1. the coarse roll grid, each roll with the coarse stage of the viewpoint search
        coarse_results = []
        for rho in self.coarse_rolls:
            r = coarse.run(SearchStrategy.stage_of(objective_for(rho), "search"), init, bounds, progress=progress)
            trace += tagged(f"roll{rho:+g}", r.trace)
            rows += r.rows
            coarse_results.append((rho, r))
        coarse_results.sort(key=lambda item: item[1].loss)  # stable: ties keep the grid's order

        # 2. a joint CMA-ES over (elevation, azimuth, roll) from the best `keep` rolls: near the poles a
        #    roll and an azimuth change look alike, so they are refined together
        rho, result = coarse_results[0]
        if self.iterations > 0:
            ends = []
            for rho0, r0 in coarse_results[: self.keep]:
                end_rho, end, used = self._joint(objective_for, rho0, r0, bounds, trace, progress)
                rows += used
                ends.append((end_rho, end))
            rho, result = min(ends, key=lambda item: item[1].loss)

        # 3. the rest of the viewpoint search at that roll
        if rest is not None:
            refined = rest.run(SearchStrategy.stage_of(objective_for(rho), "search"), result.candidate, bounds, progress=progress)
            trace += tagged(f"roll{rho:+.3g}", refined.trace)
            rows += refined.rows
            result = refined
        return RollResult(result.elevation, result.azimuth, result.loss, trace, rows, result.d_radius, roll=float(rho))

    def _joint(self, objective_for: Callable[[float], Any], rho: float, start: SearchResult, bounds: Bounds,
               trace: list[Evaluation], progress: bool) -> tuple[float, SearchResult, int]:
        import cma

        lo, hi = bounds.elevation
        es = cma.CMAEvolutionStrategy(
            [float(start.elevation), float(start.azimuth), float(rho)], self.sigma,
            {"popsize": self.popsize, "seed": self.seed, "bounds": [[lo, None, None], [hi, None, None]], "verbose": -9,
             "maxiter": self.iterations, "tolfun": 0, "tolx": 0, "tolflatfitness": 10**9},
        )
        best = (float(start.loss), float(start.elevation), float(start.azimuth), float(rho))
        rows = 0
        t = lambda v: torch.tensor([float(v)], dtype=torch.float64)  # noqa: E731
        for gen in tqdm(range(self.iterations), desc="roll cma-es", disable=not progress, leave=False):
            xs = es.ask()
            values = []
            for x in xs:
                e, a, r = float(np.clip(x[0], lo, hi)), float(x[1]) % 360.0, float(x[2])
                objective = SearchStrategy.stage_of(objective_for(r), "search")
                before = objective.rows
                with torch.no_grad():
                    v = float(torch.as_tensor(objective(t(e), t(a), t(start.d_radius))).reshape(-1)[0])
                rows += objective.rows - before
                trace.append(Evaluation(f"roll{r:+.3g}:cma:{gen}", e, a, v, start.d_radius))
                values.append(v)
                if v < best[0]:
                    best = (v, e, a, r)
            es.tell(xs, values)
        f, e, a, r = best
        return r, SearchResult(e, a, f, [], 0, start.d_radius, list(start.alternatives)), rows
