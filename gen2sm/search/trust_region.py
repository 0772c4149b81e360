r"""A refinement whose steps are in degrees and bounded: a quasi-Newton trust region with backtracking.

The official SGD (:class:`gen2sm.search.SGDRefine`) moves by ``lr × gradient``: its step in degrees
is proportional to the loss scale, so its learning rate (1400) fits one backbone, one number of
views and one weighting only. This refinement's steps do not depend on the loss scale:

1. work in degrees of arc on the viewing sphere at the start: :math:`u = (\theta,\ c\,\phi)` with
   :math:`c = \cos\theta_{start}` (``sphere_metric``; an azimuth degree at 60° elevation is half an
   arc degree), gradient :math:`g_u = (g_\theta,\ g_\phi / c)` of the loss (the refine stage's
   fixed noise; every term, or every ``term_stride``-th);
2. the step is :math:`p = -H g_u`, cut to the trust radius :math:`r` (degrees of arc), where
   :math:`H` starts as :math:`(\text{step} / \lVert g_u\rVert)\,I` — so the first step is ``step``
   degrees whatever the loss scale — and is updated by BFGS from every try (accepted or not)
   whose curvature :math:`s^\top y` is positive, which turns the zig-zag of plain normalised steps
   in an elongated valley into a few steps along it; the elevation is clamped to the bounds;
3. if :math:`f(x') < f(x)`, accept it and widen the radius (:math:`r \leftarrow \min(\gamma_+ r,
   r_{max})`); otherwise narrow it (:math:`r \leftarrow \gamma_- \min(r, \lVert s\rVert)`) and, if
   the failed step was more than :math:`\arccos(`\ ``reset_cos``\ :math:`)` away from :math:`-g_u`,
   restart the model (:math:`H \leftarrow (r / \lVert g_u\rVert) I`): a model learned from noisy
   gradients can point across the valley and keep every later step tiny;
4. stop when the tries are spent, when :math:`r < r_{min}`, or — the early stop, ``settle`` — after
   two tries in a row whose steps were shorter than ``settle`` degrees of arc (accepted or not): the
   pose is settled, and the remaining tries' rows are saved. Two, not one: a quasi-Newton model
   learned along one direction can take one short step across the valley before a long one along
   it. ``settle = 0`` (the default) never stops early.

Each try is one loss-and-gradient evaluation (the gradient at an accepted point is the next step's
direction), and so is each start: a refinement costs at most ``starts + iterations`` evaluations of
the refine stage's rows (``iterations`` is the budget of all starts together).

Whatever the loss scale, the path is the same (``H`` scales inversely with it) and no step
exceeds ``max_step``; a step that does not lower the loss is never taken, so the result is never worse than the start. With
``starts > 1`` it also refines the :attr:`~gen2sm.search.Candidate.alternatives` of the previous
stage (the grid's best viewpoints in other azimuth basins, ``GridSearch(keep=...)``) and returns the
best end point — the second basin of a near-symmetric object is explored instead of dropped. An
alternative whose starting loss is more than ``alternative_ratio`` times the chosen one's is not
refined; the tries are a budget of all starts together (the chosen candidate first, what it leaves
to the others).
The radius delta (a nuisance parameter) is kept as it comes in.
"""

from __future__ import annotations

import math
from typing import Any

import torch
from tqdm.auto import tqdm

from gen2sm._checks import check_positive_int
from gen2sm.search.base import Bounds, Candidate, Evaluation, SearchObjective, SearchResult, SearchStrategy

__all__ = ["TrustRegionRefine"]


class TrustRegionRefine(SearchStrategy):
    """Bounded quasi-Newton trust-region refinement in degrees (module docstring).

    Args:
        iterations: tries in all, shared by the starts that are refined (each try is one
            loss-and-gradient evaluation): the chosen candidate may use all but
            ``iterations // (starts + 1)`` per other start, and what a start leaves when it stops
            early goes to the next.
        step: initial trust radius, degrees.
        min_step: stop when the radius falls below this, degrees.
        max_step: largest radius, degrees.
        grow, shrink: radius factors after an accepted / a rejected try.
        starts: refine the incoming candidate and up to ``starts - 1`` of its alternatives.
        alternative_ratio: refine an alternative only if its starting loss is at most this many
            times the chosen candidate's (every start costs one evaluation; the others share the tries).
        sphere_metric: measure steps in degrees of arc on the viewing sphere at the start (an
            azimuth step of ``x`` at elevation ``θ`` counts ``x cos θ``), so a step is as long at 60°
            elevation as at 0°.
        term_stride: use every ``term_stride``-th term of the objective's sum (e.g. every other
            intermediate view with 2; the same terms at every try, so steps compare), which divides
            the refinement's rows by about that much; 1 uses all.
        reset_cos: after a try that does not lower the loss and whose step made a cosine below
            this with the steepest descent direction, start the quasi-Newton model again (the next
            try steps down the gradient by the narrowed radius). A curvature learned from noisy
            gradients (a finite-difference oracle's, or a few terms' with ``term_stride``) can
            otherwise point across the valley and keep every later step tiny; a good model's step
            that merely overshoots keeps its model. 0 never resets, 1 resets after every rejection.
        settle: the early stop, degrees of arc (module docstring, 4.): stop a start after two tries in
            a row with steps shorter than this; 0 never stops early. ``benchmarks/frontier.py``
            measures what it saves and costs (configuration ``"light settle 0.5"``).
    """

    purpose = "refine"
    uses_gradient = True

    def __init__(self, iterations: int = 13, step: float = 4.0, min_step: float = 0.05, max_step: float = 8.0,
                 grow: float = 2.0, shrink: float = 0.25, starts: int = 2, term_stride: int = 2,
                 alternative_ratio: float = 4.0, sphere_metric: bool = True, reset_cos: float = 1.0,
                 settle: float = 0.0) -> None:
        self.iterations = check_positive_int(iterations, "iterations", integral_floats=False)
        self.term_stride = check_positive_int(term_stride, "term_stride", integral_floats=False)
        self.starts = check_positive_int(starts, "starts", integral_floats=False)
        if not (0 < min_step <= step <= max_step):
            raise ValueError(f"need 0 < min_step <= step <= max_step, got {min_step}, {step}, {max_step}")
        if not (grow >= 1.0 and 0.0 < shrink < 1.0):
            raise ValueError(f"need grow >= 1 and 0 < shrink < 1, got {grow}, {shrink}")
        self.step, self.min_step, self.max_step = float(step), float(min_step), float(max_step)
        self.grow, self.shrink = float(grow), float(shrink)
        if not alternative_ratio >= 1.0:
            raise ValueError(f"alternative_ratio must be >= 1, got {alternative_ratio}")
        self.alternative_ratio, self.sphere_metric = float(alternative_ratio), bool(sphere_metric)
        if not 0.0 <= reset_cos <= 1.0:
            raise ValueError(f"reset_cos must be in [0, 1], got {reset_cos}")
        self.reset_cos = float(reset_cos)
        if isinstance(settle, bool) or not isinstance(settle, (int, float)) or not 0.0 <= settle < math.inf:
            raise ValueError(f"settle must be a finite number of degrees >= 0 (0: no early stop), got {settle!r}")
        self.settle = float(settle)

    def _terms(self, objective: SearchObjective) -> Any:
        n = int(getattr(objective, "n_terms", 1))
        return None if self.term_stride == 1 or n < 2 else list(range(0, n, self.term_stride))

    def _at(self, objective: SearchObjective, el: float, az: float, dr: float, terms: Any) -> tuple[float, torch.Tensor]:
        t = lambda v: torch.tensor([float(v)], dtype=torch.float64)  # noqa: E731
        loss, g_el, g_az, _ = objective.value_and_grad(t(el), t(az), t(dr), terms=terms)
        return float(loss.reshape(-1)[0]), torch.tensor([float(g_el.reshape(-1)[0]), float(g_az.reshape(-1)[0])], dtype=torch.float64)

    def _refine(self, objective: SearchObjective, start: tuple[float, float, float, torch.Tensor], dr: float, bounds: Bounds,
                tag: str, trace: list[Evaluation], tries: int, terms: Any) -> tuple[float, float, float, int]:
        el, az, f, g = start
        used = 0
        # coordinates u = (elevation, azimuth * c) in degrees of arc at the start (c = cos of its elevation)
        c = max(math.cos(math.radians(el)), 1e-2) if self.sphere_metric else 1.0
        to_u = torch.tensor([1.0, 1.0 / c], dtype=torch.float64)  # d f / d u = g * to_u
        gu = g * to_u
        norm = float(gu.norm())
        if not norm > 0.0 or not math.isfinite(norm):
            return el, az, f, 0
        H = torch.eye(2, dtype=torch.float64) * (self.step / norm)  # first step: `step` degrees, whatever the loss scale
        eye = torch.eye(2, dtype=torch.float64)
        radius = self.step
        short = 0  # consecutive tries whose step was shorter than `settle` (the early stop)
        for k in range(tries):
            if radius < self.min_step:
                break
            p = -(H @ gu)
            length = float(p.norm())
            if not length > 0.0 or not math.isfinite(length):
                break
            if length > radius:
                p = p * (radius / length)
            e_new = min(max(el + float(p[0]), bounds.elevation[0]), bounds.elevation[1])
            a_new = az + float(p[1]) / c
            f_new, g_new = self._at(objective, e_new, a_new, dr, terms)  # one evaluation per try
            used += 1
            trace.append(Evaluation(f"{tag}:{k}", e_new, a_new % 360.0, f_new, dr))
            gu_new = g_new * to_u
            s_u = torch.tensor([e_new - el, (a_new - az) * c], dtype=torch.float64)
            y = gu_new - gu
            sy = float(s_u @ y)
            if sy > 1e-12 * float(s_u.norm()) * float(y.norm()):  # BFGS update of the inverse Hessian, from every try
                rho = 1.0 / sy
                H = (eye - rho * torch.outer(s_u, y)) @ H @ (eye - rho * torch.outer(y, s_u)) + rho * torch.outer(s_u, s_u)
            short = short + 1 if float(s_u.norm()) < self.settle else 0
            if f_new < f:
                el, az, f, gu = e_new, a_new, f_new, gu_new
                radius = min(radius * self.grow, self.max_step)
            else:
                radius = min(radius, float(s_u.norm())) * self.shrink
                # the model's step strayed from steepest descent and failed: start the model again (the
                # next try steps down the gradient by the narrowed radius)
                if self.reset_cos >= 1.0 or -float(p @ gu) < self.reset_cos * float(p.norm()) * float(gu.norm()):
                    H = eye * (radius / max(float(gu.norm()), 1e-300))
            if short >= 2:  # the early stop: two short steps in a row, the pose is settled
                break
        return el, az, f, used

    def run(self, objective: SearchObjective | Any, init: Candidate, bounds: Bounds = Bounds(), progress: bool = False) -> SearchResult:
        objective = self.stage_of(objective, self.purpose)
        rows0 = objective.rows
        terms = self._terms(objective)
        dr = float(init.d_radius)
        points = [(init.require_elevation("trust_region"), float(init.azimuth))] + list(init.alternatives)[: self.starts - 1]
        trace: list[Evaluation] = []
        starts = []
        for i, (el, az) in enumerate(points):
            f, g = self._at(objective, float(el), float(az), dr, terms)
            trace.append(Evaluation(f"trust:{i}:start", float(el), float(az) % 360.0, f, dr))
            starts.append((float(el), float(az), f, g))
        # an alternative is refined only if it starts within `alternative_ratio` of the chosen candidate
        kept = [0] + [i for i in range(1, len(starts)) if starts[i][2] <= self.alternative_ratio * starts[0][2]]
        # the tries: the chosen candidate may use all but a third of them per other start; what a start
        # leaves (it stopped early) goes to the next
        remaining, ends = self.iterations, []
        reserve = max(1, self.iterations // (len(kept) + 1)) if len(kept) > 1 else 0
        for j, i in enumerate(tqdm(kept, desc="refine", disable=not progress, leave=False)):
            later = len(kept) - 1 - j
            budget = remaining - later * reserve if j == 0 else remaining // (later + 1)
            el, az, f, used = self._refine(objective, starts[i], dr, bounds, f"trust:{i}", trace, max(budget, 0), terms)
            remaining -= used
            ends.append((el, az, f))
        el, az, f = min(ends, key=lambda e: e[2])
        return SearchResult(elevation=el, azimuth=az % 360.0, loss=f, trace=trace, rows=objective.rows - rows0, d_radius=dr)
