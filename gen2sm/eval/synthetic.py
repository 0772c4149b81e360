"""Run the estimator on synthetic pairs of rendered objects and measure its errors.

Used by the end-to-end test and by ``benchmarks/oracle_accuracy.py``: for each object, an
estimator is composed from a preset with the oracle backbone for that object, the reference is
prepared once, and every query of the object is estimated. The renders come from the oracle's own
renderer, so views and the oracle agree on size, field of view and lighting.
"""

from __future__ import annotations

import dataclasses
import statistics
import time
from collections.abc import Sequence
from itertools import groupby

from gen2sm import geometry
from gen2sm.data.pairs import SyntheticPair
from gen2sm.estimator import Gen2SM
from gen2sm.images import load_view

__all__ = ["PairResult", "run_oracle_pairs", "summarize"]


@dataclasses.dataclass(frozen=True)
class PairResult:
    """Outcome of one pair: the truth, the estimate and its errors (degrees)."""

    pair: SyntheticPair
    elevation: float
    azimuth: float
    rotation_error: float
    elevation_error: float
    azimuth_error: float
    rows: int
    seconds: float


def run_oracle_pairs(
    pairs: Sequence[SyntheticPair],
    preset: str = "light",
    overrides: Sequence[str] = (),
    progress: bool = False,
) -> list[PairResult]:
    """Estimate every pair with ``Gen2SM.from_config(preset, ["backbone=oracle", "backbone.mesh=OBJ", ...])``.

    Pairs of the same object that follow each other share one reference (prepared once) if their
    reference viewpoints are equal.
    """
    results: list[PairResult] = []
    for (obj, ref_vp), group in groupby(pairs, key=lambda p: (p.object, p.reference)):
        est = Gen2SM.from_config(
            preset, ["backbone=oracle", f"backbone.mesh={obj}", f"progress={progress}", *overrides]
        )
        renderer = est.backbone.renderer
        reference = load_view(renderer.render(*ref_vp))
        # The method needs the elevation of the looked-at reference camera (known here from the pose).
        reference = reference.with_elevation(reference.meta["looked_at_viewpoint"]["elevation"])
        state = est.prepare_reference(reference)
        for pair in group:
            query = load_view(renderer.render(*pair.query))
            start = time.perf_counter()
            pose = est.estimate(state, query)
            seconds = time.perf_counter() - start
            err = float(geometry.rotation_error(pose.rotation, pair.gt_rotation()))
            results.append(
                PairResult(
                    pair=pair,
                    elevation=pose.elevation,
                    azimuth=pose.azimuth,
                    rotation_error=err,
                    elevation_error=pose.elevation - pair.query[0],
                    azimuth_error=float(geometry.azimuth_difference(pose.azimuth, pair.azimuth_difference)),
                    rows=pose.rows,
                    seconds=seconds,
                )
            )
    return results


def summarize(results: Sequence[PairResult]) -> dict[str, float]:
    """Median, mean and maximum rotation error, accuracies, and mean rows/seconds per query."""
    errors = [r.rotation_error for r in results]
    out = {
        "pairs": float(len(results)),
        "median": statistics.median(errors),
        "mean": statistics.fmean(errors),
        "max": max(errors),
        **geometry.accuracy(errors, thresholds=(3.0, 5.0, 10.0, 15.0, 30.0)),
        "rows_per_query": statistics.fmean(r.rows for r in results),
        "seconds_per_query": statistics.fmean(r.seconds for r in results),
    }
    return out
