"""Coarse-to-fine grid search over (elevation, azimuth): the official code's schedule and the paper's (§3.3).

Official schedule (``schedule="official"``):

1. **coarse elevation**: for each ``e`` in ``init + {-30, 0, +30}`` inside the open interval
   ``(-5, 88)``, every azimuth ``{0, 45, ..., 315}``; keep the elevation ``θ*`` whose best loss is
   lowest. The official code always has an initial elevation (from E2VG); when the initial
   elevation is unknown (``init.elevation is None``) the coarse round scans
   ``uninformed_elevations`` (default ``{0, 20, 40, 60}``) instead;
2. **azimuth rounds** at ``θ*``: best azimuth so far ``± {15, 30}``, then ``± {5, 10}`` (the best is
   always taken over everything evaluated at ``θ*``; ties go to the first evaluated);
3. **final elevation**: ``θ* ± 15`` where the result stays in ``(-3, 88)`` (official: ``θ* > 12`` and
   ``θ* < 73``), at the best azimuth; keep the best of ``θ*`` and these.

The paper's variant (``schedule="paper"``) uses ``± {10, 20}`` in the final elevation round;
``schedule="sphere"`` is the official one over the whole sphere (elevations in ``(-88, 88)``, an
unknown elevation scanned at ``{-60, -30, 0, 30, 60}``), for views from below. Every
round's new candidates are evaluated in **one** objective call; repeated candidates are read from a
cache. Every field can also be set directly.

**Proposals** (:attr:`gen2sm.search.Candidate.proposals`, from an initializer such as
:class:`gen2sm.initializers.EssentialInitializer`): each is evaluated in the coarse round beside the
grid, and its elevation joins the coarse elevations, so the azimuth rounds run around it when it
beats the grid. With ``skip_when_confident=c`` and the first proposal's confidence ``>= c``, the
coarse round is skipped: the azimuth rounds and the final elevation round start from that
proposal (the coarse grid's rows saved). Proposals outside the elevation bounds are dropped.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import torch
from tqdm.auto import tqdm

from gen2sm._checks import check_positive_int
from gen2sm.search.base import Bounds, Candidate, Evaluation, SearchResult, SearchObjective, SearchStrategy, azimuth_gap

__all__ = ["GridSearch", "SCHEDULES"]

_OFFICIAL: dict[str, Any] = {
    "coarse_elevation_offsets": (-30.0, 0.0, 30.0),
    "coarse_elevation_bounds": (-5.0, 88.0),
    "azimuth_step": 45.0,
    "azimuth_rounds": ((-30.0, -15.0, 15.0, 30.0), (-10.0, -5.0, 5.0, 10.0)),
    "final_elevation_offsets": (-15.0, 15.0),
    "final_elevation_bounds": (-3.0, 88.0),
    "uninformed_elevations": (0.0, 20.0, 40.0, 60.0),
}

SCHEDULES: dict[str, dict[str, Any]] = {
    "official": _OFFICIAL,
    # the official rounds over the whole sphere (views from below: use with generator.band=[-90, 90])
    "sphere": {**_OFFICIAL, "coarse_elevation_bounds": (-88.0, 88.0), "final_elevation_bounds": (-88.0, 88.0),
               "uninformed_elevations": (-60.0, -30.0, 0.0, 30.0, 60.0)},
    "paper": {**_OFFICIAL, "final_elevation_offsets": (-20.0, -10.0, 10.0, 20.0)},
}


def _alternatives(cache: dict[tuple[float, float], float], elevation: float, azimuth: float, k: int,
                  separation: float) -> list[tuple[float, float]]:
    """Up to ``k`` evaluated viewpoints, best first, each at least ``separation`` degrees of azimuth from the
    chosen one and from each other (other basins: a near-symmetric object's mirror pose)."""
    def far(a: float, b: float) -> bool:
        return azimuth_gap(a, b) >= separation

    out: list[tuple[float, float]] = []
    for (e, a), _ in sorted(cache.items(), key=lambda item: item[1]):
        if len(out) >= k:
            break
        if far(a, azimuth) and all(far(a, b) for _, b in out):
            out.append((float(e), float(a) % 360.0))
    return out


def coarse_elevations(init: Candidate, bounds: Bounds, offsets: Sequence[float], open_bounds: Sequence[float],
                      uninformed: Sequence[float]) -> list[float]:
    """The coarse round's elevations (degrees): ``init.elevation + offsets`` inside the open interval
    ``open_bounds`` and ``bounds``, or the ``uninformed`` elevations inside ``bounds`` when the initial
    elevation is unknown; an initial elevation outside the interval starts at its edge."""
    lo_b, hi_b = bounds.elevation
    lo, hi = open_bounds
    lo, hi = max(lo, lo_b - 1e-9), min(hi, hi_b + 1e-9)
    if init.elevation is None:
        elevations = [e for e in uninformed if lo_b <= e <= hi_b]
    else:
        elevations = [init.elevation + o for o in offsets if lo < init.elevation + o < hi]
    if not elevations:  # the initial elevation is outside the search interval: start at its edge
        start = 0.5 * (lo + hi) if init.elevation is None else init.elevation
        elevations = [min(max(start, lo + 1e-6), hi - 1e-6)]
    return elevations


def _key(elevation: float, azimuth: float) -> tuple[float, float]:
    return (round(float(elevation), 6), round(float(azimuth) % 360.0, 6) % 360.0)


def _best_at(cache: dict[tuple[float, float], float], elevation: float, near: Any = None) -> tuple[float, float]:
    """The best evaluated ``(azimuth, loss)`` at ``elevation`` (only azimuths with ``near(a)`` if given); insertion
    order breaks ties (the first evaluated wins)."""
    e = round(float(elevation), 6)
    items = [(a, v) for (ee, a), v in cache.items() if ee == e and (near is None or near(a))]
    return min(items, key=lambda item: item[1])


class GridSearch(SearchStrategy):
    """The coarse-to-fine grid of the official code or the paper (see the module docstring).

    Args:
        schedule: ``"official"``, ``"paper"`` or ``"sphere"``; the defaults of the fields below.
        coarse_elevation_offsets: offsets from the initial elevation for the coarse round.
        coarse_elevation_bounds: open interval the coarse elevations must lie in.
        azimuth_step: spacing of the coarse azimuths.
        azimuth_offset: the first coarse azimuth (degrees; the coarse azimuths are ``offset + k × step``).
            Official: 0. :class:`~gen2sm.search.RollSearch` staggers it between neighbouring rolls.
        azimuth_rounds: offsets around the best azimuth, one sequence per round.
        final_elevation_offsets: offsets around the chosen elevation in the last round.
        final_elevation_bounds: open interval the final elevations must lie in.
        uninformed_elevations: coarse elevations when the initial elevation is unknown.
        refine_all_elevations: run the azimuth rounds at every coarse elevation and choose the
            elevation afterwards (more robust when the loss valley runs diagonally; costs
            ``len(azimuth_rounds) * 4`` candidates per extra elevation). Official: ``False``.
        keep: how many viewpoints the result carries: the chosen one plus up to ``keep - 1``
            :attr:`~gen2sm.search.SearchResult.alternatives` (the best evaluated ones at least
            ``separation`` degrees of azimuth away from it and from each other), for a refinement
            that starts from several. Nothing extra is evaluated.
        separation: see ``keep``, degrees.
        refine_alternatives: also run the azimuth rounds and the final elevation round in the
            ``keep - 1`` other basins (each around its best coarse viewpoint, its azimuths kept
            within ``separation / 2`` of it), so each alternative reaches a refinement as precise
            as the chosen one; the best of all basins is the result. Costs ``(keep - 1) × (4 ×
            rounds + 2)`` candidates. Official: ``False``.
        skip_when_confident: a confidence in [0, 1]: when the first proposal's reaches it, the
            coarse round is skipped and the rounds start from it (module docstring); ``None``
            (default): proposals are only added to the coarse round.
    """

    purpose = "search"
    accepts_proposals = True

    def __init__(
        self,
        schedule: str = "official",
        coarse_elevation_offsets: Sequence[float] | None = None,
        coarse_elevation_bounds: Sequence[float] | None = None,
        azimuth_step: float | None = None,
        azimuth_rounds: Sequence[Sequence[float]] | None = None,
        final_elevation_offsets: Sequence[float] | None = None,
        final_elevation_bounds: Sequence[float] | None = None,
        uninformed_elevations: Sequence[float] | None = None,
        refine_all_elevations: bool = False,
        keep: int = 1,
        separation: float = 60.0,
        refine_alternatives: bool = False,
        skip_when_confident: float | None = None,
        azimuth_offset: float = 0.0,
    ) -> None:
        if skip_when_confident is not None and not 0.0 <= float(skip_when_confident) <= 1.0:
            raise ValueError(f"skip_when_confident must be a confidence in [0, 1] or None, got {skip_when_confident}")
        self.skip_when_confident = None if skip_when_confident is None else float(skip_when_confident)
        if schedule not in SCHEDULES:
            raise ValueError(f"schedule must be one of {sorted(SCHEDULES)}, got {schedule!r}")
        d = SCHEDULES[schedule]
        self.schedule = schedule
        self.coarse_elevation_offsets = tuple(float(v) for v in (coarse_elevation_offsets or d["coarse_elevation_offsets"]))
        self.coarse_elevation_bounds = tuple(float(v) for v in (coarse_elevation_bounds or d["coarse_elevation_bounds"]))
        self.azimuth_step = float(azimuth_step if azimuth_step is not None else d["azimuth_step"])
        rounds = azimuth_rounds if azimuth_rounds is not None else d["azimuth_rounds"]
        self.azimuth_rounds = tuple(tuple(float(v) for v in r) for r in rounds)
        self.final_elevation_offsets = tuple(
            float(v) for v in (final_elevation_offsets if final_elevation_offsets is not None else d["final_elevation_offsets"])
        )
        self.final_elevation_bounds = tuple(float(v) for v in (final_elevation_bounds or d["final_elevation_bounds"]))
        self.uninformed_elevations = tuple(float(v) for v in (uninformed_elevations or d["uninformed_elevations"]))
        self.refine_all_elevations = bool(refine_all_elevations)
        self.keep = check_positive_int(keep, "keep", integral_floats=False)
        if not 0.0 < separation <= 180.0:
            raise ValueError(f"separation must be in (0, 180] degrees, got {separation}")
        self.separation = float(separation)
        self.refine_alternatives = bool(refine_alternatives)
        if not 0.0 < self.azimuth_step <= 360.0:
            raise ValueError(f"azimuth_step must be in (0, 360], got {self.azimuth_step}")
        if not math.isfinite(float(azimuth_offset)):
            raise ValueError(f"azimuth_offset must be a finite number of degrees, got {azimuth_offset}")
        self.azimuth_offset = float(azimuth_offset) % 360.0
        if not self.coarse_elevation_offsets:
            raise ValueError("coarse_elevation_offsets is empty")

    def run(self, objective: SearchObjective | Any, init: Candidate, bounds: Bounds = Bounds(), progress: bool = False) -> SearchResult:
        objective = self.stage_of(objective, self.purpose)
        rows0 = objective.rows
        cache: dict[tuple[float, float], float] = {}
        trace: list[Evaluation] = []

        def evaluate(points: list[tuple[float, float]], stage: str) -> None:
            new = []
            for el, az in points:
                k = _key(el, az)
                if k not in cache and k not in {_key(*p) for p in new}:
                    new.append((k[0], k[1]))
            if not new:
                return
            el = torch.tensor([p[0] for p in new], dtype=torch.float64)
            az = torch.tensor([p[1] for p in new], dtype=torch.float64)
            with torch.no_grad():
                loss = objective(el, az)
            for (e, a), v in zip(new, torch.as_tensor(loss).reshape(-1).tolist()):
                cache[(e, a)] = float(v)
                trace.append(Evaluation(stage, e, a, float(v)))

        def best_at(elevation: float) -> tuple[float, float]:
            return _best_at(cache, elevation)

        elevations = coarse_elevations(init, bounds, self.coarse_elevation_offsets, self.coarse_elevation_bounds,
                                       self.uninformed_elevations)
        n_az = max(1, int(round(360.0 / self.azimuth_step)))
        azimuths = [(self.azimuth_offset + i * self.azimuth_step) % 360.0 for i in range(n_az)]

        lo_b, hi_b = bounds.elevation
        proposals = [(float(p[0]), float(p[1]) % 360.0, float(p[2])) for p in init.proposals if lo_b <= p[0] <= hi_b]
        skip = bool(proposals) and self.skip_when_confident is not None and proposals[0][2] >= self.skip_when_confident
        n_rounds = 1 + len(self.azimuth_rounds) + (1 if self.final_elevation_offsets else 0)
        bar = tqdm(total=n_rounds, desc="grid search", disable=not progress, leave=False)
        if skip:  # start from the confident proposal: no coarse grid
            evaluate([proposals[0][:2]], "grid:proposal")
            elevations = [_key(*proposals[0][:2])[0]]
        else:
            evaluate([(e, a) for e in elevations for a in azimuths] + [p[:2] for p in proposals], "grid:coarse")
            elevations = [round(float(e), 6) for e in elevations]
            elevations += [e for e in dict.fromkeys(_key(*p[:2])[0] for p in proposals) if e not in elevations]
        bar.update()
        # Official: refine the azimuth at the best coarse elevation only; "all": at every coarse
        # elevation (each round batched over the elevations), then choose the elevation.
        refined = elevations if self.refine_all_elevations else [min(elevations, key=lambda e: best_at(e)[1])]
        for r, offsets in enumerate(self.azimuth_rounds):
            evaluate([(e, best_at(e)[0] + o) for e in refined for o in offsets], f"grid:azimuth{r + 1}")
            bar.update()
        best_e = min(refined, key=lambda e: best_at(e)[1])
        best_a, _ = best_at(best_e)
        final = self._final_elevation(evaluate, cache, best_e, best_a, bounds, "grid:elevation")
        if self.final_elevation_offsets:
            bar.update()
        bar.close()
        el, loss = min(final, key=lambda item: item[1])
        el, az = float(el), float(best_a) % 360.0
        if self.refine_alternatives and self.keep > 1:
            basins = [(el, az, float(loss))]
            for e0, a0 in _alternatives(cache, el, az, self.keep - 1, self.separation):
                basins.append(self._refine_basin(evaluate, cache, e0, a0, bounds))
            basins.sort(key=lambda b: b[2])
            (el, az, loss), others = basins[0], basins[1:]
            alternatives = [(e, a) for e, a, _ in others]
        else:
            alternatives = _alternatives(cache, el, az, self.keep - 1, self.separation)
        return SearchResult(
            elevation=float(el), azimuth=float(az) % 360.0, loss=float(loss), trace=trace, rows=objective.rows - rows0,
            alternatives=alternatives,
        )

    def _final_elevation(self, evaluate: Any, cache: dict[tuple[float, float], float], elevation: float, azimuth: float,
                         bounds: Bounds, stage: str) -> list[tuple[float, float]]:
        """The final elevation round at ``azimuth`` around ``elevation``: ``(elevation, loss)`` of it and of each offset."""
        final = [(elevation, cache[_key(elevation, azimuth)])]
        if self.final_elevation_offsets:
            (flo, fhi), (lo_b, hi_b) = self.final_elevation_bounds, bounds.elevation
            extra = [elevation + o for o in self.final_elevation_offsets
                     if flo < elevation + o < fhi and lo_b <= elevation + o <= hi_b]
            evaluate([(e, azimuth) for e in extra], stage)
            final += [(round(e, 6), cache[_key(e, azimuth)]) for e in extra]
        return final

    def _refine_basin(self, evaluate: Any, cache: dict[tuple[float, float], float], e0: float, a0: float,
                      bounds: Bounds) -> tuple[float, float, float]:
        """The azimuth rounds and the final elevation round in the basin around ``(e0, a0)``: its best ``(el, az, loss)``."""
        e0 = round(float(e0), 6)

        def near(a: float) -> bool:
            return azimuth_gap(a, a0) <= self.separation / 2.0

        for r, offsets in enumerate(self.azimuth_rounds):
            evaluate([(e0, _best_at(cache, e0, near)[0] + o) for o in offsets], f"grid:basin:azimuth{r + 1}")
        a_best, _ = _best_at(cache, e0, near)
        e, v = min(self._final_elevation(evaluate, cache, e0, a_best, bounds, "grid:basin:elevation"), key=lambda item: item[1])
        return float(e), float(a_best) % 360.0, float(v)
