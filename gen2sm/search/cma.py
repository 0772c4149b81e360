"""CMA-ES over (elevation, azimuth) with batched asks, through pycma.

Each generation asks for ``popsize`` candidates and evaluates them in **one** objective call. The
elevation is bounded (pycma's boundary handling); the azimuth is periodic — candidates are wrapped
to [0, 360) when evaluated, while the search distribution lives on the real line. The result is
the best candidate evaluated. Deterministic for a fixed ``seed``.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch
from tqdm.auto import tqdm

from gen2sm.search.base import Bounds, Candidate, Evaluation, SearchResult, SearchObjective, SearchStrategy

__all__ = ["CMASearch"]


class CMASearch(SearchStrategy):
    """CMA-ES search (see the module docstring).

    Args:
        iterations: number of generations.
        popsize: candidates per generation (one batched objective call each).
        sigma: initial step size in degrees.
        stds: per-coordinate scaling of ``sigma``: ``(elevation, azimuth)``.
        seed: pycma seed (must be positive; pycma treats 0 as "random").
    """

    purpose = "search"

    def __init__(
        self,
        iterations: int = 12,
        popsize: int = 16,
        sigma: float = 30.0,
        stds: tuple[float, float] = (0.5, 2.0),
        seed: int = 1,
    ) -> None:
        if not isinstance(iterations, int) or iterations < 1 or not isinstance(popsize, int) or popsize < 2:
            raise ValueError(f"iterations must be >= 1 and popsize >= 2, got {iterations}, {popsize}")
        if sigma <= 0 or min(stds) <= 0:
            raise ValueError(f"sigma and stds must be positive, got {sigma}, {stds}")
        if not isinstance(seed, int) or seed < 1:
            raise ValueError(f"seed must be a positive integer (pycma treats 0 as random), got {seed!r}")
        self.iterations, self.popsize, self.sigma = iterations, popsize, float(sigma)
        self.stds, self.seed = (float(stds[0]), float(stds[1])), seed

    def run(self, objective: SearchObjective | Any, init: Candidate, bounds: Bounds = Bounds(), progress: bool = False) -> SearchResult:
        import cma

        objective = self.stage_of(objective, self.purpose)
        rows0 = objective.rows
        lo, hi = bounds.elevation
        start = 30.0 if init.elevation is None else init.elevation  # unknown: mid upper hemisphere
        x0 = [min(max(start, lo), hi), init.azimuth]
        es = cma.CMAEvolutionStrategy(
            x0,
            self.sigma,
            {
                "popsize": self.popsize,
                "seed": self.seed,
                "bounds": [[lo, None], [hi, None]],
                "CMA_stds": list(self.stds),
                "verbose": -9,
                "maxiter": self.iterations,
                "tolfun": 0,
                "tolx": 0,
                "tolflatfitness": 10**9,
            },
        )
        trace: list[Evaluation] = []
        best = (float("inf"), x0[0], x0[1] % 360.0)
        for gen in tqdm(range(self.iterations), desc="cma-es", disable=not progress, leave=False):
            xs = es.ask()
            pts = np.asarray(xs, dtype=np.float64)
            el = torch.from_numpy(np.clip(pts[:, 0], lo, hi).copy())
            az = torch.from_numpy(np.mod(pts[:, 1], 360.0))
            with torch.no_grad():
                loss = torch.as_tensor(objective(el, az)).reshape(-1).double()
            values = loss.tolist()
            for e, a, v in zip(el.tolist(), az.tolist(), values):
                trace.append(Evaluation(f"cma:{gen}", e, a, float(v)))
                if v < best[0]:
                    best = (float(v), e, a)
            es.tell(xs, values)
        # a local search: the previous stage's other basins (GridSearch(keep=...)) pass on to a refinement
        return SearchResult(elevation=best[1], azimuth=best[2], loss=best[0], trace=trace, rows=objective.rows - rows0,
                            alternatives=list(init.alternatives))
