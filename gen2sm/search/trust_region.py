r"""A refinement whose steps are in degrees and bounded: normalised-gradient trust-region steps with backtracking.

The official SGD (:class:`gen2sm.search.SGDRefine`) moves by ``lr × gradient``: its step in degrees
is proportional to the loss scale, so its learning rate (1400) fits one backbone, one number of
views and one weighting only. This refinement uses the gradient only for its **direction**:

1. at the current viewpoint :math:`x` (elevation, azimuth in degrees) take the loss :math:`f(x)` and
   its gradient :math:`g` (the refine stage's fixed noise, every term);
2. try :math:`x' = x - r\,g/\lVert g\rVert` with the trust radius :math:`r` (degrees, elevation
   clamped to the bounds);
3. if :math:`f(x') < f(x)`, accept it and widen the radius (:math:`r \leftarrow \min(\gamma_+ r,
   r_{max})`); otherwise narrow it (:math:`r \leftarrow \gamma_- r`) and try again;
4. stop after ``iterations`` tries or when :math:`r < r_{min}`.

Whatever the loss scale, the first step is ``step`` degrees and no step exceeds ``max_step``; a
step that does not lower the loss is never taken, so the result is never worse than the start. With
``starts > 1`` it also refines the :attr:`~gen2sm.search.Candidate.alternatives` of the previous
stage (the grid's best viewpoints in other azimuth basins, ``GridSearch(keep=...)``) and returns the
best end point — the second basin of a near-symmetric object is explored instead of dropped.
The radius delta (a nuisance parameter) is kept as it comes in.
"""

from __future__ import annotations

from typing import Any

import torch
from tqdm.auto import tqdm

from gen2sm._checks import check_positive_int
from gen2sm.search.base import Bounds, Candidate, Evaluation, SearchObjective, SearchResult, SearchStrategy

__all__ = ["TrustRegionRefine"]


class TrustRegionRefine(SearchStrategy):
    """Bounded degree-step refinement (module docstring).

    Args:
        iterations: tries per start (each costs one loss evaluation; an accepted one also a gradient).
        step: initial trust radius, degrees.
        min_step: stop when the radius falls below this, degrees.
        max_step: largest radius, degrees.
        grow, shrink: radius factors after an accepted / a rejected try.
        starts: refine the incoming candidate and up to ``starts - 1`` of its alternatives.
    """

    purpose = "refine"

    def __init__(self, iterations: int = 8, step: float = 2.0, min_step: float = 0.05, max_step: float = 8.0,
                 grow: float = 2.0, shrink: float = 0.25, starts: int = 1) -> None:
        self.iterations = check_positive_int(iterations, "iterations", integral_floats=False)
        self.starts = check_positive_int(starts, "starts", integral_floats=False)
        if not (0 < min_step <= step <= max_step):
            raise ValueError(f"need 0 < min_step <= step <= max_step, got {min_step}, {step}, {max_step}")
        if not (grow >= 1.0 and 0.0 < shrink < 1.0):
            raise ValueError(f"need grow >= 1 and 0 < shrink < 1, got {grow}, {shrink}")
        self.step, self.min_step, self.max_step = float(step), float(min_step), float(max_step)
        self.grow, self.shrink = float(grow), float(shrink)

    def _refine(self, objective: SearchObjective, el: float, az: float, dr: float, bounds: Bounds, tag: str,
                trace: list[Evaluation]) -> tuple[float, float, float]:
        t = lambda v: torch.tensor([float(v)], dtype=torch.float64)  # noqa: E731
        loss, g_el, g_az, _ = objective.value_and_grad(t(el), t(az), t(dr))
        f = float(loss.reshape(-1)[0])
        g = torch.tensor([float(g_el.reshape(-1)[0]), float(g_az.reshape(-1)[0])], dtype=torch.float64)
        trace.append(Evaluation(f"{tag}:start", el, az % 360.0, f, dr))
        radius = self.step
        for k in range(self.iterations):
            norm = float(g.norm())
            if radius < self.min_step or not norm > 0.0:
                break
            d = -g / norm
            e_new = float(bounds.clamp(t(el + radius * float(d[0])))[0])
            a_new = az + radius * float(d[1])
            with torch.no_grad():
                f_new = float(torch.as_tensor(objective(t(e_new), t(a_new), t(dr))).reshape(-1)[0])
            trace.append(Evaluation(f"{tag}:{k}", e_new, a_new % 360.0, f_new, dr))
            if f_new < f:
                el, az, f = e_new, a_new, f_new
                radius = min(radius * self.grow, self.max_step)
                if k + 1 < self.iterations:
                    _, g_el, g_az, _ = objective.value_and_grad(t(el), t(az), t(dr))
                    g = torch.tensor([float(g_el.reshape(-1)[0]), float(g_az.reshape(-1)[0])], dtype=torch.float64)
            else:
                radius *= self.shrink
        return el, az, f

    def run(self, objective: SearchObjective | Any, init: Candidate, bounds: Bounds = Bounds(), progress: bool = False) -> SearchResult:
        objective = self.stage_of(objective, self.purpose)
        rows0 = objective.rows
        starts = [(init.require_elevation("trust_region"), float(init.azimuth))] + list(init.alternatives)[: self.starts - 1]
        trace: list[Evaluation] = []
        ends = []
        for i, (el, az) in enumerate(tqdm(starts, desc="refine", disable=not progress, leave=False)):
            ends.append(self._refine(objective, float(el), float(az), float(init.d_radius), bounds, f"trust:{i}", trace))
        el, az, f = min(ends, key=lambda e: e[2])
        return SearchResult(elevation=el, azimuth=az % 360.0, loss=f, trace=trace, rows=objective.rows - rows0,
                            d_radius=float(init.d_radius))
