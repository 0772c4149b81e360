"""Run an estimator on synthetic pairs of rendered objects and measure its errors.

:func:`run_pairs` estimates :class:`gen2sm.data.pairs.SyntheticPair` s with any estimator: for each
object and reference the reference is rendered and prepared once, then every query of it is
rendered and estimated. :func:`run_oracle_pairs` does so with the oracle backbone of each object,
whose own renderer draws the views, so views and the oracle agree on size, field of view and
lighting. :func:`summarize`, :func:`chance_baseline`, :func:`no_change_errors` and
:func:`error_histogram` read the results (the end-to-end tests and the benchmarks print them).
"""

from __future__ import annotations

import dataclasses
import statistics
import time
from collections.abc import Callable, Sequence
from itertools import groupby
from typing import Any

import numpy as np
import torch

from gen2sm import geometry
from gen2sm.data.pairs import SyntheticPair
from gen2sm.estimator import Gen2SM
from gen2sm.eval.metrics import random_azimuth_errors
from gen2sm.images import load_view

__all__ = ["PairResult", "run_pairs", "run_oracle_pairs", "summarize", "chance_baseline", "viewpoint_change", "no_change_errors",
           "error_histogram"]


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
    roll_error: float = 0.0


def run_oracle_pairs(
    pairs: Sequence[SyntheticPair],
    preset: str = "light",
    overrides: Sequence[str] = (),
    progress: bool = False,
    known_query_elevation: bool = False,
    on_result: Callable[[PairResult], None] | None = None,
) -> list[PairResult]:
    """Estimate every pair with ``Gen2SM.from_config(preset, ["backbone=oracle", "backbone.mesh=OBJ", ...])``.

    Pairs of the same object that follow each other share one reference (prepared once) if their
    reference viewpoints are equal. ``known_query_elevation`` and ``on_result`` as :func:`run_pairs`.
    """

    def estimator(obj: str) -> Gen2SM:
        return Gen2SM.from_config(preset, ["backbone=oracle", f"backbone.mesh={obj}", f"progress={progress}", *overrides])

    return run_pairs(pairs, estimator, on_result=on_result, known_query_elevation=known_query_elevation)


def run_pairs(
    pairs: Sequence[SyntheticPair],
    estimator_for: Callable[[str], Gen2SM],
    renderer_for: Callable[[str, Gen2SM], Any] | None = None,
    on_result: Callable[[PairResult], None] | None = None,
    known_query_elevation: bool = False,
    known_reference_elevation: bool = True,
) -> list[PairResult]:
    """Estimate every pair with the estimator ``estimator_for(object)``.

    Args:
        pairs: the pairs; consecutive pairs with the same object and reference share one prepared
            reference.
        estimator_for: builds the estimator of an object (once per reference).
        renderer_for: the renderer of an object's views; default: the oracle backbone's own renderer
            if the backbone has one, else a 128-px lit :class:`~gen2sm.data.synthetic.Renderer`.
        on_result: called after every pair (e.g. to save progress).
        known_query_elevation: start the search at the query's true (looked-at) elevation, as the
            official code starts from an elevation estimate; otherwise the search scans elevations
            (or the estimator's elevation estimator supplies it).
        known_reference_elevation: give the reference its true (looked-at) elevation; ``False``:
            the estimator's elevation estimator must supply it (``elevation=one2345``).
    """
    results: list[PairResult] = []
    for (obj, ref_vp), group in groupby(pairs, key=lambda p: (p.object, p.reference)):
        est = estimator_for(obj)
        if renderer_for is not None:
            renderer = renderer_for(obj, est)
        elif hasattr(est.backbone, "renderer"):
            renderer = est.backbone.renderer
        else:
            from gen2sm.data.synthetic import Renderer, load_mesh

            renderer = Renderer(load_mesh(obj), size=128)
        reference = load_view(renderer.render(*ref_vp))
        # The method needs the elevation of the looked-at reference camera (known here from the pose).
        if known_reference_elevation:
            reference = reference.with_elevation(reference.meta["looked_at_viewpoint"]["elevation"])
        state = est.prepare_reference(reference)
        for pair in group:
            query = load_view(renderer.render(*pair.query, roll=pair.query_roll))
            if known_query_elevation:
                query = query.with_elevation(query.meta["looked_at_viewpoint"]["elevation"])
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
                    roll_error=float(geometry.azimuth_difference(pose.roll, pair.query_roll)),
                )
            )
            if on_result is not None:
                on_result(results[-1])
    return results


def viewpoint_change(pair: SyntheticPair) -> float:
    """The viewpoint change of a pair: the angle of its ground-truth relative rotation, degrees."""
    return float(geometry.rotation_error(pair.gt_rotation(), torch.eye(3, dtype=torch.float64)))


def chance_baseline(results: Sequence[PairResult], threshold: float = 30.0, n_azimuths: int = 720) -> tuple[float, float]:
    """Accuracy of a random-azimuth guess (at the true query elevation) and the p-value of ``results``.

    For pair ``i``, ``p_i`` is the fraction of uniformly spaced azimuths whose rotation error is below
    ``threshold``; the number of successes of the random baseline is then Poisson-binomial, and the
    p-value is the exact probability that it reaches the observed number of successes.

    Returns:
        ``(mean chance accuracy, one-sided p-value)``.
    """
    if not results:
        raise ValueError("no results")
    ps = []
    for r in results:
        err = random_azimuth_errors(r.pair.reference[0], r.pair.query[0], r.pair.gt_rotation(), n_azimuths)
        ps.append(float((err < threshold).double().mean()))
    dist = np.zeros(len(ps) + 1)
    dist[0] = 1.0
    for p in ps:  # Poisson-binomial distribution of the number of chance successes
        dist[1:] = dist[1:] * (1 - p) + dist[:-1] * p
        dist[0] *= 1 - p
    k = sum(r.rotation_error < threshold for r in results)
    return float(np.mean(ps)), float(dist[k:].sum())


def error_histogram(results: Sequence[PairResult], bins: int = 12) -> list[int]:
    """Counts of the azimuth error (estimate − truth, wrapped to [-180, 180)) in ``bins`` equal bins."""
    e = np.array([r.azimuth_error for r in results], dtype=np.float64)
    e = (e + 180.0) % 360.0 - 180.0
    counts, _ = np.histogram(e, bins=bins, range=(-180.0, 180.0))
    return counts.tolist()


def no_change_errors(results: Sequence[PairResult]) -> list[float]:
    """Rotation errors of the "no change" guess (the query at the reference's own viewpoint): each pair's viewpoint change."""
    return [viewpoint_change(r.pair) for r in results]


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
