r"""Pose-estimation metrics in the layout of the paper's tables.

The paper (and its official evaluation code) reports the **rotation accuracy** at a
threshold — the fraction of pairs whose rotation error (:func:`gen2sm.geometry.rotation_error`, the
geodesic angle of :math:`R_{gt}^\top R_{pred}`) is *strictly* below it — computed **per object and then
averaged over objects** (every object counts the same, whatever its number of pairs). Table 2 splits
the pairs by their viewpoint change δ (the angle of the ground-truth relative rotation).

:func:`pose_metrics` computes, from per-pair errors:

* ``acc{t}`` — the per-object accuracies averaged over objects, at each threshold (default 5/10/15/30°);
* ``pooled_acc{t}`` — the same over all pairs at once (what a per-pair table reads);
* ``median`` — the median rotation error over all pairs;
* ``per_object`` — each object's pairs, accuracies and median;
* ``by_change`` — for each viewpoint-change bin ``[lo, hi)``: pairs, acc15, acc30 and median (averaged
  over the objects that have pairs in the bin, as the headline numbers);
* ``change_at_least`` — the same for δ ≥ 120° and δ ≥ 150° (Table 2's hard subsets);
* ``elevation_median`` / ``elevation_mean`` — of the absolute elevation errors, when given.

Bins with no pair report ``pairs = 0`` and ``None`` for the rest (never a NaN in a JSON file).

:func:`random_azimuth_errors` gives what a model-free guess scores on one pair: the rotation errors
of the query at its true elevation and evenly spaced azimuths (the random-azimuth baseline of the
demo and the benchmarks).
"""

from __future__ import annotations

import statistics
from collections.abc import Sequence
from typing import Any

import torch

from gen2sm import geometry

__all__ = ["THRESHOLDS", "CHANGE_BINS", "CHANGE_AT_LEAST", "pose_metrics", "random_azimuth_errors"]

#: accuracy thresholds (degrees) of the paper's tables
THRESHOLDS = (5.0, 10.0, 15.0, 30.0)
#: viewpoint-change bin edges (degrees)
CHANGE_BINS = (0.0, 30.0, 60.0, 90.0, 120.0, 150.0, 180.0)
#: the hard subsets of Table 2: viewpoint change at least this (degrees)
CHANGE_AT_LEAST = (120.0, 150.0)


def _group(errors: list[float], objects: list[str], thresholds: Sequence[float]) -> dict[str, Any]:
    """Per-object accuracies and medians, and their unweighted mean over objects."""
    per: dict[str, list[float]] = {}
    for e, o in zip(errors, objects):
        per.setdefault(o, []).append(e)
    per_object = {o: {"pairs": len(es), "median": statistics.median(es), **geometry.accuracy(es, thresholds)}
                  for o, es in per.items()}
    keys = [f"acc{float(t):g}" for t in thresholds]
    out = {k: statistics.fmean(v[k] for v in per_object.values()) for k in keys}
    return {**out, "per_object": per_object}


def _subset(errors: list[float], objects: list[str], keep: list[bool]) -> dict[str, Any]:
    es = [e for e, k in zip(errors, keep) if k]
    os_ = [o for o, k in zip(objects, keep) if k]
    if not es:
        return {"pairs": 0, "acc15": None, "acc30": None, "median": None}
    g = _group(es, os_, (15.0, 30.0))
    return {"pairs": len(es), "acc15": g["acc15"], "acc30": g["acc30"], "median": statistics.median(es)}


def pose_metrics(
    rotation_errors: Sequence[float],
    objects: Sequence[str],
    viewpoint_changes: Sequence[float] | None = None,
    elevation_errors: Sequence[float | None] | None = None,
    thresholds: Sequence[float] = THRESHOLDS,
    change_bins: Sequence[float] = CHANGE_BINS,
    change_at_least: Sequence[float] = CHANGE_AT_LEAST,
) -> dict[str, Any]:
    """The metrics of the module docstring for per-pair errors.

    Args:
        rotation_errors: rotation error of each pair, degrees ``(P,)``.
        objects: the object of each pair ``(P,)`` (accuracies are averaged over objects).
        viewpoint_changes: the viewpoint change δ of each pair, degrees (for ``by_change`` and
            ``change_at_least``; omitted if ``None``).
        elevation_errors: signed or absolute elevation errors (degrees; ``None`` where unknown).
        thresholds: accuracy thresholds, degrees.
        change_bins: increasing bin edges of the viewpoint change, degrees.
        change_at_least: the δ ≥ x subsets.

    Returns:
        A JSON-serialisable dict (module docstring).

    Raises:
        ValueError: empty input, lengths that differ, a negative or non-finite error, or bin edges
            that do not increase.

    Example:
        >>> m = pose_metrics([1.0, 20.0, 40.0], ["a", "a", "b"], thresholds=(30,))
        >>> m["acc30"], m["pooled_acc30"]  # object a: 2 of 2, object b: 0 of 1
        (0.5, 0.6666666666666666)
    """
    errors = [float(e) for e in rotation_errors]
    objs = [str(o) for o in objects]
    if not errors:
        raise ValueError("pose_metrics needs at least one pair")
    if len(objs) != len(errors):
        raise ValueError(f"{len(errors)} rotation errors but {len(objs)} objects; give one object per pair")
    bad = [e for e in errors if not (e >= 0.0 and e < float("inf"))]
    if bad:
        raise ValueError(f"rotation errors must be finite and >= 0 degrees, got {bad[:3]}")
    grouped = _group(errors, objs, thresholds)
    out: dict[str, Any] = {
        "pairs": len(errors),
        "objects": len(grouped["per_object"]),
        **{k: v for k, v in grouped.items() if k != "per_object"},
        **{f"pooled_{k}": v for k, v in geometry.accuracy(errors, thresholds).items()},
        "median": statistics.median(errors),
        "per_object": grouped["per_object"],
    }
    if viewpoint_changes is not None:
        changes = [float(d) for d in viewpoint_changes]
        if len(changes) != len(errors):
            raise ValueError(f"{len(errors)} rotation errors but {len(changes)} viewpoint changes")
        edges = [float(b) for b in change_bins]
        if len(edges) < 2 or any(b <= a for a, b in zip(edges, edges[1:])):
            raise ValueError(f"change_bins must be at least two increasing edges, got {edges}")
        out["by_change"] = [
            {"lo": lo, "hi": hi, **_subset(errors, objs, [lo <= d < hi or (hi == edges[-1] and d == hi) for d in changes])}
            for lo, hi in zip(edges, edges[1:])
        ]
        out["change_at_least"] = {f"{float(x):g}": _subset(errors, objs, [d >= float(x) for d in changes]) for x in change_at_least}
    if elevation_errors is not None:
        if len(elevation_errors) != len(errors):
            raise ValueError(f"{len(errors)} rotation errors but {len(elevation_errors)} elevation errors")
        known = [abs(float(e)) for e in elevation_errors if e is not None]
        out["elevation_pairs"] = len(known)
        out["elevation_median"] = statistics.median(known) if known else None
        out["elevation_mean"] = statistics.fmean(known) if known else None
    return out


def random_azimuth_errors(
    reference_elevation: float,
    query_elevation: float,
    truth: torch.Tensor,
    n_azimuths: int = 720,
    reference_rect: torch.Tensor | None = None,
    query_rect: torch.Tensor | None = None,
    upright: str = "looked_at",
) -> torch.Tensor:
    """Rotation errors of guessing the query at its elevation and each of ``n_azimuths`` even azimuths.

    The guesses are read into rotations as the estimator reads a viewpoint
    (:func:`gen2sm.geometry.relative_rotation` with the views' look-at rotations and ``upright``), at
    the azimuths ``360 k / n_azimuths`` relative to the reference, and compared with ``truth``.

    Args:
        reference_elevation, query_elevation: degrees (the query's true one).
        truth: ``(3, 3)`` ground-truth reference-camera → query-camera rotation.
        n_azimuths: how many evenly spaced azimuths.
        reference_rect, query_rect: the views' look-at rotations ``(3, 3)`` (identity if ``None``).
        upright: ``"looked_at"`` or ``"image"`` (:func:`gen2sm.geometry.camera_rotation`).

    Returns:
        ``(n_azimuths,)`` float64 rotation errors, degrees; e.g. the fraction under 30° is the chance
        that a uniformly random azimuth lands within 30°.

    Example:
        >>> truth = geometry.relative_rotation(0.0, 0.0, 100.0)  # on the equator, 100° round
        >>> round(float(random_azimuth_errors(0.0, 0.0, truth, n_azimuths=4)[1]), 6)  # the guess at 90°
        10.0
    """
    az = torch.arange(n_azimuths, dtype=torch.float64) * (360.0 / n_azimuths)
    R = geometry.relative_rotation(torch.full_like(az, reference_elevation), torch.full_like(az, query_elevation), az,
                                   reference_rect, query_rect, upright=upright)
    return geometry.rotation_error(R, truth.expand(n_azimuths, 3, 3))
