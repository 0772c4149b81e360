r"""Successive halving over the coarse grid with intermediate-view pruning: fewer rows where they do not decide.

The official grid (:class:`gen2sm.search.GridSearch`) spends the full sum over all ``N``
intermediate views on every candidate, although most coarse candidates are far from the answer and
a few views already tell them apart. This search spends its rows in **rungs**:

1. **coarse rung 0**: every coarse candidate (the grid's coarse elevations × azimuths every
   ``azimuth_step``) on the first ``rungs[0]`` terms of the sum;
2. **rung r > 0**: the best ``keep[r - 1]`` candidates (the survivors) also get the terms up to
   ``rungs[r]``, losses accumulated (the loss is a sum over terms, so a survivor's loss is its sum
   over the same terms as every other survivor's: they compare);
3. **azimuth rounds at the best basins**: around each of the best ``basins`` surviving viewpoints
   (at least ``separation`` degrees of azimuth apart), azimuth rounds (``± 15`` then ``± 5`` by
   default) batched over the basins, every candidate on the last rung's terms;
   each basin keeps its own elevation, so the finer azimuth rounds run at the best *elevations*, not
   the best one only (a narrow basin the coarse grid stepped over at one elevation is found at another);
4. **the decision between basins** (``decide_terms``): where a wrong choice costs most — a
   near-symmetric object's mirror basin — the basins' best viewpoints are compared on more terms
   (the views nearest each of them, in turn) before one is chosen;
5. **final elevation round** ``± final_elevation_offsets`` at the best viewpoint, as the grid's (none
   by default).

Which terms come first is the **view pruning** (``view_order``):

* ``"spread"`` — every ``N / n``-th term (the Fibonacci index runs over elevations and azimuths, so
  a stride spreads the views over the hemisphere);
* ``"nearest"`` — from rung 1 on, the terms whose intermediate viewpoints are nearest the best
  candidate so far (the objective's optional ``term_viewpoints``, ``(n_terms, 2)`` elevation and
  azimuth in degrees; the two-side objective has it). A view near the candidate is generated from
  a small viewpoint change and is predicted from the query by a small change: its residual is the
  one that discriminates (the paper's light version prunes the intermediate viewpoints the same way);
  every survivor gets the same terms, so losses still compare. Without ``term_viewpoints`` it falls
  back to ``"spread"``.

Rows: a candidate on ``n`` terms costs ``n / N`` of the grid's rows for it. ``benchmarks/frontier.py``
measures the rows and accuracy of its configurations (``search=halving``, ``search=halving_trust``: its
own config groups in ``benchmarks/configs``, added with ``extra_search_path``) beside the presets'.
The result carries the other basins as :attr:`~gen2sm.search.SearchResult.alternatives` for a
refinement that starts from several (:class:`gen2sm.search.TrustRegionRefine`); its ``loss`` is
the sum over the last rung's terms.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import torch
from tqdm.auto import tqdm

from gen2sm._checks import check_positive_int
from gen2sm.search.base import Bounds, Candidate, Evaluation, SearchObjective, SearchResult, SearchStrategy, azimuth_gap
from gen2sm.search.grid import SCHEDULES, coarse_elevations

__all__ = ["HalvingGridSearch", "VIEW_ORDERS", "spread_terms", "nearest_terms"]

#: how the terms of each rung are chosen (module docstring)
VIEW_ORDERS = ("spread", "nearest")


def spread_terms(n_terms: int, n: int) -> list[int]:
    """``n`` term indices spread evenly over ``range(n_terms)`` (every ``n_terms / n``-th, from 0), sorted.

    Example: ``spread_terms(64, 4) == [0, 16, 32, 48]``; ``n >= n_terms`` gives all terms.
    """
    n_terms, n = int(n_terms), int(n)
    if n >= n_terms:
        return list(range(n_terms))
    return sorted({int(i * n_terms // n) for i in range(n)})


def nearest_terms(viewpoints: torch.Tensor, elevation: float, azimuth: float) -> list[int]:
    """Term indices ordered by the angle between their viewpoint and ``(elevation, azimuth)``, nearest first.

    Args:
        viewpoints: ``(T, 2)`` elevation and azimuth in degrees (the objective's ``term_viewpoints``).
        elevation, azimuth: the viewpoint to be near, degrees.

    Returns:
        A permutation of ``range(T)``; ties keep the index order.
    """
    vp = torch.as_tensor(viewpoints, dtype=torch.float64).reshape(-1, 2)
    e1, e2 = torch.deg2rad(vp[:, 0]), torch.deg2rad(torch.tensor(float(elevation), dtype=torch.float64))
    da = torch.deg2rad(vp[:, 1] - float(azimuth))
    cos = torch.sin(e1) * torch.sin(e2) + torch.cos(e1) * torch.cos(e2) * torch.cos(da)
    return [int(i) for i in torch.argsort(-cos.clamp(-1.0, 1.0), stable=True)]


class HalvingGridSearch(SearchStrategy):
    """Successive halving over the coarse grid with view pruning (see the module docstring).

    Args:
        schedule: ``"official"``, ``"paper"`` or ``"sphere"``: the grid schedule whose coarse
            elevations, azimuth step, azimuth rounds and final elevation round are the defaults of
            the fields below (:data:`gen2sm.search.grid.SCHEDULES`).
        rungs: terms per candidate after each rung, increasing, e.g. ``(4, 8)``; capped at the
            objective's ``n_terms``. The azimuth and final rounds use the last rung's terms.
        keep: survivors after each rung but the last, one per rung transition (``len(rungs) - 1``
            values), e.g. ``(8,)``: the best 8 coarse candidates get rung 1.
        basins: how many of the best surviving viewpoints (``separation`` apart in azimuth) get the
            azimuth rounds; the others are returned as alternatives.
        separation: minimum azimuth gap between basins, degrees.
        view_order: ``"spread"`` or ``"nearest"`` (:data:`VIEW_ORDERS`).
        decide_terms: after the azimuth rounds, compare the basins' best viewpoints on this many
            terms (more than the last rung's: the views nearest each of them in turn) before
            choosing one; the final elevation round then uses them too. ``None``: the last rung's.
        azimuth_rounds: offsets around each basin's best azimuth, one sequence per round; ``None``:
            ``± 15`` then ``± 5`` (each round brings a unimodal basin's minimum from within 22.5° of
            the coarse azimuth to within 7.5°, then 2.5°; the grid's official rounds, ``± {15, 30}``
            then ``± {5, 10}``, spend twice the candidates on the same resolution).
        final_elevation_offsets: the final elevation round's offsets; none by default (the search
            starts at a given elevation; a refinement after it moves the elevation by less than the
            grid's ``± 15``); ``None``: the schedule's.
        coarse_elevation_offsets, coarse_elevation_bounds, azimuth_step, final_elevation_bounds,
        uninformed_elevations: as :class:`gen2sm.search.GridSearch`'s (``None``: the schedule's).
    """

    purpose = "search"

    def __init__(
        self,
        schedule: str = "official",
        rungs: Sequence[int] = (3, 8),
        keep: Sequence[int] = (6,),
        basins: int = 2,
        separation: float = 60.0,
        view_order: str = "nearest",
        decide_terms: int | None = 20,
        coarse_elevation_offsets: Sequence[float] | None = None,
        coarse_elevation_bounds: Sequence[float] | None = None,
        azimuth_step: float | None = None,
        azimuth_rounds: Sequence[Sequence[float]] | None = None,
        final_elevation_offsets: Sequence[float] | None = (),
        final_elevation_bounds: Sequence[float] | None = None,
        uninformed_elevations: Sequence[float] | None = None,
    ) -> None:
        if schedule not in SCHEDULES:
            raise ValueError(f"schedule must be one of {sorted(SCHEDULES)}, got {schedule!r}")
        d = SCHEDULES[schedule]
        self.schedule = schedule
        self.rungs = tuple(check_positive_int(r, "rungs", integral_floats=False) for r in rungs)
        if not self.rungs or any(b <= a for a, b in zip(self.rungs, self.rungs[1:])):
            raise ValueError(f"rungs must be a non-empty increasing sequence of term counts, e.g. [4, 8]; got {list(rungs)}")
        self.keep = tuple(check_positive_int(k, "keep", integral_floats=False) for k in keep)
        if len(self.keep) != len(self.rungs) - 1:
            raise ValueError(f"keep needs one survivor count per rung transition ({len(self.rungs) - 1} for rungs "
                             f"{list(self.rungs)}), got {list(keep)}")
        if any(b > a for a, b in zip(self.keep, self.keep[1:])):
            raise ValueError(f"keep must not increase from rung to rung, got {list(keep)}")
        self.basins = check_positive_int(basins, "basins", integral_floats=False)
        if not 0.0 < float(separation) <= 180.0:
            raise ValueError(f"separation must be in (0, 180] degrees, got {separation}")
        self.separation = float(separation)
        if view_order not in VIEW_ORDERS:
            raise ValueError(f"view_order must be one of {VIEW_ORDERS}, got {view_order!r}")
        self.view_order = view_order
        self.decide_terms = None if decide_terms is None else check_positive_int(decide_terms, "decide_terms", integral_floats=False)

        def pick(value: Any, key: str) -> Any:
            return d[key] if value is None else value

        self.coarse_elevation_offsets = tuple(float(v) for v in pick(coarse_elevation_offsets, "coarse_elevation_offsets"))
        self.coarse_elevation_bounds = tuple(float(v) for v in pick(coarse_elevation_bounds, "coarse_elevation_bounds"))
        self.azimuth_step = float(pick(azimuth_step, "azimuth_step"))
        rounds = ((-15.0, 15.0), (-5.0, 5.0)) if azimuth_rounds is None else azimuth_rounds
        self.azimuth_rounds = tuple(tuple(float(v) for v in r) for r in rounds)
        self.final_elevation_offsets = tuple(float(v) for v in pick(final_elevation_offsets, "final_elevation_offsets"))
        self.final_elevation_bounds = tuple(float(v) for v in pick(final_elevation_bounds, "final_elevation_bounds"))
        self.uninformed_elevations = tuple(float(v) for v in pick(uninformed_elevations, "uninformed_elevations"))
        if not 0.0 < self.azimuth_step <= 360.0:
            raise ValueError(f"azimuth_step must be in (0, 360], got {self.azimuth_step}")
        if not self.coarse_elevation_offsets:
            raise ValueError("coarse_elevation_offsets is empty")

    # -- helpers -----------------------------------------------------------------------------------
    def _coarse(self, init: Candidate, bounds: Bounds) -> list[tuple[float, float]]:
        """The coarse candidates, as :class:`gen2sm.search.GridSearch` chooses them."""
        elevations = coarse_elevations(init, bounds, self.coarse_elevation_offsets, self.coarse_elevation_bounds,
                                       self.uninformed_elevations)
        n_az = max(1, int(round(360.0 / self.azimuth_step)))
        return [(round(float(e), 6), round(i * self.azimuth_step, 6)) for e in elevations for i in range(n_az)]

    def _order(self, objective: SearchObjective, n_terms: int, best: tuple[float, float] | None) -> list[int]:
        """All term indices in the order rungs take them (``best``: the best viewpoint so far, for "nearest")."""
        spread = spread_terms(n_terms, self.rungs[0])
        rest = [i for i in range(n_terms) if i not in set(spread)]
        viewpoints = getattr(objective, "term_viewpoints", None)
        if self.view_order == "nearest" and best is not None and viewpoints is not None:
            near = [i for i in nearest_terms(viewpoints, *best) if i not in set(spread)]
            return spread + near
        # spread the rest too: each later stride through what is left starts half a step in, between the taken ones
        order, left = list(spread), rest
        while left:
            n = max(1, min(len(left), self.rungs[0]))
            take = sorted({left[int((i + 0.5) * len(left) / n)] for i in range(n)})
            order += take
            left = [i for i in left if i not in set(take)]
        return order

    def _distinct_basins(self, ranked: list[tuple[float, float]]) -> list[tuple[float, float]]:
        """Up to ``basins`` points of ``ranked`` (best first), each at least ``separation`` degrees of azimuth from the others kept."""
        basins: list[tuple[float, float]] = []
        for p in ranked:
            if len(basins) >= self.basins:
                break
            if all(azimuth_gap(p[1], b[1]) >= self.separation for b in basins):
                basins.append(p)
        return basins

    def _decide_order(self, objective: Any, order: list[int], last: int, ends: list[tuple[float, float]],
                      n_terms: int) -> tuple[list[int], int]:
        """``(order, depth)`` with more terms where the basins' ends are decided: up to ``decide_terms``
        terms, taken in turn nearest each end (so no basin is judged on views chosen for another)."""
        upto = min(self.decide_terms, n_terms)
        used = set(order[:last])
        viewpoints = getattr(objective, "term_viewpoints", None)
        lists = [[i for i in (order if viewpoints is None else nearest_terms(viewpoints, *e)) if i not in used] for e in ends]
        extra: list[int] = []
        while len(extra) < upto - last and any(lists):
            for lst in lists:
                while lst and lst[0] in extra:
                    lst.pop(0)
                if lst and len(extra) < upto - last:
                    extra.append(lst.pop(0))
        return order[:last] + extra + [i for i in order[last:] if i not in set(extra)], last + len(extra)

    # -- run ---------------------------------------------------------------------------------------
    def run(self, objective: SearchObjective | Any, init: Candidate, bounds: Bounds = Bounds(), progress: bool = False) -> SearchResult:
        objective = self.stage_of(objective, self.purpose)
        rows0 = objective.rows
        n_terms = max(1, int(getattr(objective, "n_terms", 1)))
        rungs = [min(r, n_terms) for r in self.rungs]
        trace: list[Evaluation] = []
        # loss[p]: the sum over the terms evaluated at p so far, the first depth[p] of ``order``
        loss: dict[tuple[float, float], float] = {}
        depth: dict[tuple[float, float], int] = {}
        order = self._order(objective, n_terms, None)

        def key(e: float, a: float) -> tuple[float, float]:
            return (round(float(e), 6), round(float(a) % 360.0, 6) % 360.0)

        def evaluate(points: list[tuple[float, float]], upto: int, stage: str) -> None:
            """Bring every point to the first ``upto`` ordered terms (new points from 0), one objective call per depth."""
            by_depth: dict[int, list[tuple[float, float]]] = {}
            for p in dict.fromkeys(key(*p) for p in points):
                d = depth.get(p, 0)
                if d < upto:
                    by_depth.setdefault(d, []).append(p)
            for d, pts in by_depth.items():
                terms = order[d:upto] if (d, upto) != (0, n_terms) else None
                el = torch.tensor([p[0] for p in pts], dtype=torch.float64)
                az = torch.tensor([p[1] for p in pts], dtype=torch.float64)
                with torch.no_grad():
                    values = torch.as_tensor(objective(el, az, terms=terms)).reshape(-1).tolist()
                for p, v in zip(pts, values):
                    loss[p] = loss.get(p, 0.0) + float(v)
                    depth[p] = upto
                    trace.append(Evaluation(stage, p[0], p[1], loss[p]))

        def ranked(upto: int) -> list[tuple[float, float]]:
            """Evaluated points at depth ``upto``, best first (insertion order breaks ties)."""
            return sorted((p for p in loss if depth[p] == upto), key=lambda p: loss[p])

        n_stages = len(rungs) + len(self.azimuth_rounds) + (1 if self.final_elevation_offsets else 0)
        bar = tqdm(total=n_stages, desc="halving grid", disable=not progress, leave=False)
        survivors = self._coarse(init, bounds)
        evaluate(survivors, rungs[0], "halving:rung0")
        bar.update()
        for r in range(1, len(rungs)):
            survivors = ranked(rungs[r - 1])[: self.keep[r - 1]]
            if self.view_order == "nearest":
                head = order[: rungs[r - 1]]
                tail = [i for i in self._order(objective, n_terms, survivors[0]) if i not in set(head)]
                order = head + tail
            evaluate(survivors, rungs[r], f"halving:rung{r}")
            bar.update()
        last = rungs[-1]
        basins = self._distinct_basins(ranked(last))

        def best_near(b: tuple[float, float]) -> tuple[float, float]:
            """The best point at depth ``last`` at ``b``'s elevation within ``separation / 2`` of its azimuth."""
            pts = [p for p in ranked(last) if p[0] == b[0] and azimuth_gap(p[1], b[1]) <= self.separation / 2.0]
            return pts[0] if pts else b

        for r, offsets in enumerate(self.azimuth_rounds):
            centres = [best_near(b) for b in basins]
            evaluate([(c[0], c[1] + o) for c in centres for o in offsets], last, f"halving:azimuth{r + 1}")
            bar.update()
        ends = [best_near(b) for b in basins]
        if self.decide_terms is not None and len(ends) > 1 and self.decide_terms > last:
            order, last = self._decide_order(objective, order, last, ends, n_terms)
            evaluate(ends, last, "halving:decide")
        best = min(ends, key=lambda p: loss[p])
        if self.final_elevation_offsets:
            (flo, fhi), (lo_b, hi_b) = self.final_elevation_bounds, bounds.elevation
            extra = [(best[0] + o, best[1]) for o in self.final_elevation_offsets
                     if flo < best[0] + o < fhi and lo_b <= best[0] + o <= hi_b]
            evaluate(extra, last, "halving:elevation")
            best = min([best, *(key(*p) for p in extra)], key=lambda p: loss[p])
            bar.update()
        bar.close()
        alternatives = [(float(e), float(a)) for e, a in ends if azimuth_gap(a, best[1]) >= self.separation]
        alternatives.sort(key=lambda p: loss[key(*p)])
        return SearchResult(elevation=float(best[0]), azimuth=float(best[1]) % 360.0, loss=float(loss[best]), trace=trace,
                            rows=objective.rows - rows0, alternatives=alternatives)
