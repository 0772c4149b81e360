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
   viewpoint search (the grid) runs on the query rolled by :math:`\rho`;
2. a **joint CMA-ES** over (elevation, azimuth, roll) from each of the best ``keep`` starts
   (``iterations`` generations of ``popsize``, each candidate its own rolled query): near the poles
   a roll and an azimuth change look alike, so they are refined together, not one after the other.
   The starts are drawn from every coarse roll's result *and its alternatives* (the grid's other
   azimuth basins, ``GridSearch(keep=...)``), best loss first, skipping one in the same basin
   (within ``separation`` degrees of azimuth) at a neighbouring roll (within ``step``) of a start
   already taken: the coarse grid's losses of a near-symmetric object's mirror basin, or of the
   roll-and-azimuth valley near the poles, are too close to trust the best one alone.
   The ``midpoints`` best starts also start a run half-way to the better of their neighbouring rolls'
   results in the same basin (roll, elevation and azimuth averaged): near the poles the true roll
   and azimuth lie on a long valley between two coarse rolls, and a CMA-ES from one end can settle in
   a shallow dip of it (rolled queries are measured by ``benchmarks/oracle_accuracy.py --query-roll``).
   The best start's CMA-ES then runs on for ``extra_iterations`` generations (screen all, converge one);
3. the **rest of the viewpoint search** (the refinement) on the query at the best end's roll, from
   its viewpoint (the basins were compared in step 2, each with its own roll).

The estimated query roll is :math:`\psi = -\rho` (:attr:`gen2sm.estimator.PoseEstimate.roll`, in
:meth:`gen2sm.data.synthetic.Renderer.render`'s convention), and the returned rotation includes it
(:func:`gen2sm.geometry.relative_rotation`). Off by default (``roll=grid`` turns it on): it
multiplies the grid's rows by the number of coarse rolls and adds ``((keep + midpoints) × iterations +
extra_iterations) × popsize`` candidates.
"""

from __future__ import annotations

import copy
import dataclasses
from collections.abc import Callable
from typing import Any

import numpy as np
import torch

from tqdm.auto import tqdm

from gen2sm._checks import check_finite, check_nonnegative_int, check_positive_int
from gen2sm.search.base import Bounds, Candidate, Evaluation, SearchObjective, SearchResult, SearchStrategy, azimuth_gap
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
            the coarse grid, from each start (``iterations=0`` skips it).
        extra_iterations: more generations for the best start's CMA-ES after all have run
            ``iterations`` (the starts are screened cheaply, the best one is converged).
        seed: the CMA-ES seed (a positive integer).
        keep: how many starts the joint CMA-ES runs from (the best end wins; module docstring):
            near the poles a wrong roll with a compensating azimuth may win the coarse grid, and a
            near-symmetric object's mirror basin may beat the true one at the coarse resolution.
        separation: azimuth degrees within which two starts at neighbouring rolls count as one basin.
        stagger: every other coarse roll's grid has its coarse azimuths shifted by half the grid's
            ``azimuth_step`` (a staggered lattice over roll and azimuth: a narrow azimuth basin that one
            roll's grid steps over is sampled at the neighbouring rolls, at no extra rows). Needs a coarse
            stage with ``azimuth_step`` and ``azimuth_offset`` (:class:`~gen2sm.search.GridSearch`).
        midpoints: how many of the best starts also get a start half-way to their neighbouring roll
            (module docstring); each costs ``iterations × popsize`` candidates. 0 turns it off.
    """

    def __init__(self, range: tuple[float, float] | list[float] = (-45.0, 45.0), step: float = 15.0,
                 iterations: int = 8, popsize: int = 12, sigma: float = 5.0, seed: int = 1, keep: int = 4,
                 separation: float = 60.0, extra_iterations: int = 16, stagger: bool = False,
                 midpoints: int = 1) -> None:
        lo, hi = (float(v) for v in range)
        check_finite([lo, hi, step, sigma], "roll search settings")
        if not lo <= hi:
            raise ValueError(f"roll range must satisfy lo <= hi, got {range}")
        if not step > 0:
            raise ValueError(f"step must be positive, got {step}")
        if not sigma > 0:
            raise ValueError(f"sigma must be positive, got {sigma}")
        self.iterations = check_nonnegative_int(iterations, "iterations")
        self.extra_iterations = check_nonnegative_int(extra_iterations, "extra_iterations")
        self.range, self.step, self.sigma = (lo, hi), float(step), float(sigma)
        self.popsize = check_positive_int(popsize, "popsize", integral_floats=False)
        self.seed = check_positive_int(seed, "seed", integral_floats=False)
        self.keep = check_positive_int(keep, "keep", integral_floats=False)
        if not 0.0 <= separation <= 180.0:
            raise ValueError(f"separation must be in [0, 180] degrees, got {separation}")
        self.separation = float(separation)
        if not isinstance(stagger, (bool, np.bool_)):
            raise ValueError(f"stagger must be true or false, got {stagger!r}")
        self.stagger = bool(stagger)
        self.midpoints = check_nonnegative_int(midpoints, "midpoints")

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

        # 1. the coarse roll grid, each roll with the coarse stage of the viewpoint search (staggered: every
        #    other roll's coarse azimuths shifted by half a step)
        shifted = self._shifted(coarse) if self.stagger else coarse
        coarse_results = []
        for k, rho in enumerate(self.coarse_rolls):
            r = (shifted if k % 2 else coarse).run(SearchStrategy.stage_of(objective_for(rho), "search"), init, bounds,
                                                   progress=progress)
            trace += tagged(f"roll{rho:+g}", r.trace)
            rows += r.rows
            coarse_results.append((rho, r))
        coarse_results.sort(key=lambda item: item[1].loss)  # stable: ties keep the grid's order

        # 2. a joint CMA-ES over (elevation, azimuth, roll) from the best `keep` starts of all rolls and
        #    basins: near the poles a roll and an azimuth change look alike, so they are refined together
        rho, result = coarse_results[0]
        if self.iterations > 0:
            starts = self._starts(coarse_results)
            starts += self._midpoints(starts, coarse_results)
            runs = [self._joint(objective_for, rho0, r0, bounds, trace, progress) for rho0, r0 in starts]
            best = min(runs, key=lambda j: j.best[0])
            # the best start's CMA-ES runs on: its covariance has learnt the valley (near the poles a long
            # one, where a roll trades for an azimuth)
            self._generations(best, objective_for, self.extra_iterations, bounds, trace, progress)
            rows += sum(j.rows for j in runs)
            rho, result = best.result()

        # 3. the rest of the viewpoint search at that roll
        if rest is not None:
            refined = rest.run(SearchStrategy.stage_of(objective_for(rho), "search"), result.candidate, bounds, progress=progress)
            trace += tagged(f"roll{rho:+.3g}", refined.trace)
            rows += refined.rows
            result = refined
        return RollResult(result.elevation, result.azimuth, result.loss, trace, rows, result.d_radius, roll=float(rho))

    @staticmethod
    def _shifted(coarse: SearchStrategy) -> SearchStrategy:
        """A copy of the coarse stage with its coarse azimuths shifted by half its ``azimuth_step``."""
        if not (hasattr(coarse, "azimuth_step") and hasattr(coarse, "azimuth_offset")):
            raise ValueError(f"stagger needs a coarse stage with azimuth_step and azimuth_offset (a GridSearch), "
                             f"got {type(coarse).__name__}")
        shifted = copy.copy(coarse)
        shifted.azimuth_offset = (coarse.azimuth_offset + 0.5 * coarse.azimuth_step) % 360.0
        return shifted

    def _starts(self, coarse_results: list[tuple[float, SearchResult]]) -> list[tuple[float, SearchResult]]:
        """The joint stage's starts: the best ``keep`` of every coarse roll's result and alternatives
        (those evaluated in its trace), one per basin of neighbouring rolls (module docstring)."""
        entries = []  # (loss, order, roll, result)
        for rho, r in coarse_results:
            for point in self._points(r):
                entries.append((float(point.loss), len(entries), rho, point))
        entries.sort(key=lambda item: (item[0], item[1]))
        starts: list[tuple[float, SearchResult]] = []
        for _, _, rho, r in entries:
            if len(starts) == self.keep:
                break
            if any(abs(rho - rho_s) <= self.step + 1e-9 and azimuth_gap(r.azimuth, r_s.azimuth) < self.separation
                   for rho_s, r_s in starts):
                continue  # the same basin at a neighbouring roll as a start already taken
            starts.append((rho, r))
        return starts

    @staticmethod
    def _points(r: SearchResult) -> list[SearchResult]:
        """A coarse result and those of its alternatives that its trace evaluated (an alternative the coarse
        stage did not evaluate cannot be ranked: left out), each with its loss, best of the trace."""
        points = [r]
        for e, a in r.alternatives:
            losses = [ev.loss for ev in r.trace if abs(ev.elevation - e) < 1e-6 and azimuth_gap(ev.azimuth, a) < 1e-6]
            if losses:
                points.append(SearchResult(float(e), float(a), float(min(losses)), [], 0, r.d_radius))
        return points

    def _midpoints(self, starts: list[tuple[float, SearchResult]],
                   coarse_results: list[tuple[float, SearchResult]]) -> list[tuple[float, SearchResult]]:
        """Starts half-way between each of the best ``midpoints`` starts and the best point of the same basin
        (azimuth within ``separation``) at a neighbouring coarse roll: ``(roll, SearchResult)`` pairs whose
        roll, elevation and azimuth (on the circle) are the two ends' means; their loss is ``inf`` (not yet
        evaluated: the joint CMA-ES's best is what it evaluates).

        >>> a, b = SearchResult(60.0, 350.0, 2.0, [], 0), SearchResult(50.0, 20.0, 3.0, [], 0)
        >>> [(rho, r.elevation, r.azimuth) for rho, r in RollSearch(midpoints=1)._midpoints([(0.0, a)], [(0.0, a), (15.0, b)])]
        [(7.5, 55.0, 5.0)]
        """
        out: list[tuple[float, SearchResult]] = []
        for rho0, r0 in starts[: self.midpoints]:
            best: tuple[float, float, float, float] | None = None  # (loss, roll, elevation, azimuth)
            for rho, r in coarse_results:
                if abs(abs(rho - rho0) - self.step) > 1e-9:
                    continue
                for point in self._points(r):
                    if azimuth_gap(point.azimuth, r0.azimuth) < self.separation and (best is None or point.loss < best[0]):
                        best = (float(point.loss), float(rho), float(point.elevation), float(point.azimuth))
            if best is None:
                continue
            gap = (best[3] - float(r0.azimuth) + 180.0) % 360.0 - 180.0
            out.append((0.5 * (rho0 + best[1]), SearchResult(0.5 * (float(r0.elevation) + best[2]),
                                                              (float(r0.azimuth) + 0.5 * gap) % 360.0,
                                                              float("inf"), [], 0, r0.d_radius)))
        return out

    def _joint(self, objective_for: Callable[[float], Any], rho: float, start: SearchResult, bounds: Bounds,
               trace: list[Evaluation], progress: bool) -> _Joint:
        """A joint CMA-ES over (elevation, azimuth, roll) from ``(start, rho)``, run for ``iterations`` generations."""
        import cma

        lo, hi = bounds.elevation
        es = cma.CMAEvolutionStrategy(
            [float(start.elevation), float(start.azimuth), float(rho)], self.sigma,
            {"popsize": self.popsize, "seed": self.seed, "bounds": [[lo, None, None], [hi, None, None]], "verbose": -9,
             "tolfun": 0, "tolx": 0, "tolflatfitness": 10**9},
        )
        joint = _Joint(es, (float(start.loss), float(start.elevation), float(start.azimuth), float(rho)), start.d_radius)
        self._generations(joint, objective_for, self.iterations, bounds, trace, progress)
        return joint

    def _generations(self, joint: _Joint, objective_for: Callable[[float], Any], n: int, bounds: Bounds,
                     trace: list[Evaluation], progress: bool) -> None:
        """Run ``n`` more generations of ``joint``'s CMA-ES (each candidate its own rolled query)."""
        lo, hi = bounds.elevation
        t = lambda v: torch.tensor([float(v)], dtype=torch.float64)  # noqa: E731
        for _ in tqdm(range(n), desc="roll cma-es", disable=not progress, leave=False):
            xs = joint.es.ask()
            values = []
            for x in xs:
                e, a, r = float(np.clip(x[0], lo, hi)), float(x[1]) % 360.0, float(x[2])
                objective = SearchStrategy.stage_of(objective_for(r), "search")
                before = objective.rows
                with torch.no_grad():
                    v = float(torch.as_tensor(objective(t(e), t(a), t(joint.d_radius))).reshape(-1)[0])
                joint.rows += objective.rows - before
                trace.append(Evaluation(f"roll{r:+.3g}:cma:{joint.generation}", e, a, v, joint.d_radius))
                values.append(v)
                if v < joint.best[0]:
                    joint.best = (v, e, a, r)
            joint.es.tell(xs, values)
            joint.generation += 1


@dataclasses.dataclass
class _Joint:
    """A joint CMA-ES run: the strategy, its best ``(loss, elevation, azimuth, roll)`` so far, rows spent."""

    es: Any
    best: tuple[float, float, float, float]
    d_radius: float
    rows: int = 0
    generation: int = 0

    def result(self) -> tuple[float, SearchResult]:
        f, e, a, r = self.best
        return r, SearchResult(e, a, f, [], 0, self.d_radius)
