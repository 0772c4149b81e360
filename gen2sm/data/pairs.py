"""Reference/query pairs of synthetic objects with known poses, for tests, benchmarks and demos.

:func:`synthetic_pairs` draws, for each object, one reference viewpoint and several query
viewpoints whose azimuth differences are stratified over 0–360° (so every pair set covers small
and large viewpoint changes) and whose elevations are uniform in a range. Deterministic for a seed.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence

import numpy as np
import torch

from gen2sm import geometry
from gen2sm._checks import check_positive_int

__all__ = ["SyntheticPair", "synthetic_pairs"]


@dataclasses.dataclass(frozen=True)
class SyntheticPair:
    """A reference and a query viewpoint of one object: ``(elevation°, azimuth°, radius)`` each.

    ``query_roll`` turns the query camera about its optical axis (degrees,
    :meth:`gen2sm.data.synthetic.Renderer.render`'s ``roll``).
    """

    object: str
    reference: tuple[float, float, float]
    query: tuple[float, float, float]
    query_roll: float = 0.0

    @property
    def azimuth_difference(self) -> float:
        """Query azimuth minus reference azimuth, degrees in [0, 360)."""
        return float((self.query[1] - self.reference[1]) % 360.0)

    def gt_rotation(self) -> torch.Tensor:
        """Ground-truth reference-camera → query-camera rotation (OpenCV), ``(3, 3)`` float64."""
        Rr = geometry.viewpoint_to_rotation(self.reference[0], self.reference[1])
        Rq = geometry.viewpoint_to_rotation(self.query[0], self.query[1])
        if self.query_roll:
            Rq = geometry.rotation_z(self.query_roll) @ Rq
        return Rq @ Rr.T


def synthetic_pairs(
    objects: Sequence[str],
    queries_per_object: int,
    seed: int = 0,
    reference_elevation: tuple[float, float] = (15.0, 45.0),
    query_elevation: tuple[float, float] = (0.0, 60.0),
    radius: float = 1.8,
    query_roll: tuple[float, float] | None = None,
) -> list[SyntheticPair]:
    """Pairs for each object: one reference, ``queries_per_object`` queries.

    The ``k``-th query of an object has an azimuth difference uniform in
    ``[360 k / n, 360 (k + 1) / n)`` and an elevation uniform in ``query_elevation``; the reference
    has an elevation uniform in ``reference_elevation`` and a uniform azimuth. With ``query_roll =
    (lo, hi)`` every query camera is also turned about its optical axis by a roll uniform in it
    (drawn from a second generator, so the viewpoints are those of the same seed without roll).
    Elevations may be negative (views from below).

    Example:
        >>> pairs = synthetic_pairs(["procedural:0"], 4, seed=0)
        >>> sorted(int(p.azimuth_difference // 90) for p in pairs)
        [0, 1, 2, 3]
    """
    queries_per_object = check_positive_int(queries_per_object, "queries_per_object")
    for lo, hi in (reference_elevation, query_elevation):
        if not (-90.0 <= lo <= hi <= 90.0):
            raise ValueError(f"elevation ranges must lie within [-90, 90] with lo <= hi, got {(lo, hi)}")
    if query_roll is not None and not (float(query_roll[0]) <= float(query_roll[1])):
        raise ValueError(f"query_roll must be (lo, hi) with lo <= hi, got {query_roll}")
    rng = np.random.default_rng(seed)
    roll_rng = np.random.default_rng([int(seed), 1])
    out = []
    n = queries_per_object
    for obj in objects:
        ref = (float(rng.uniform(*reference_elevation)), float(rng.uniform(0.0, 360.0)), float(radius))
        for k in range(n):
            d_az = 360.0 * (k + rng.uniform()) / n
            q = (float(rng.uniform(*query_elevation)), float((ref[1] + d_az) % 360.0), float(radius))
            roll = 0.0 if query_roll is None else float(roll_rng.uniform(float(query_roll[0]), float(query_roll[1])))
            out.append(SyntheticPair(str(obj), ref, q, roll))
    return out
