"""How far apart the two readings of an estimated viewpoint are: ``upright=image`` against ``looked_at``.

A viewpoint (elevation, azimuth) holds no roll; the look-at warp that frames an off-centre object
turns the camera, and so adds a roll about the new optical axis. ``upright="looked_at"`` (the
official reading) takes the warped camera as roll-free; ``upright="image"`` takes the *original*
image as upright (:func:`gen2sm.geometry.camera_rotation`). This prints the rotation angle between
the two readings of the same viewpoint for square boxes placed at random in an image (seeded), by the
box centre's distance from the image centre (in half-widths)::

    python benchmarks/upright_readings.py --boxes 500 --seed 0
"""

from __future__ import annotations

import argparse
import os
import sys

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))

from gen2sm import geometry  # noqa: E402


def readings_gap(boxes: int = 500, seed: int = 0, size: int = 512, side: tuple[float, float] = (40.0, 200.0)) -> tuple[np.ndarray, np.ndarray]:
    """``(gap degrees, offset in half-widths)`` of ``boxes`` random boxes and viewpoints (elevation 0–60°)."""
    rng = np.random.default_rng(seed)
    f = float(np.hypot(size, size))  # load_view's default intrinsics
    K = np.array([[f, 0.0, size / 2.0], [0.0, f, size / 2.0], [0.0, 0.0, 1.0]])
    gaps, offsets = [], []
    for _ in range(boxes):
        s = rng.uniform(*side)
        cx, cy = rng.uniform(s / 2, size - s / 2, size=2)
        rect = geometry.look_at_rotation((cx - s / 2, cy - s / 2, cx + s / 2, cy + s / 2), K)
        el, az = rng.uniform(0.0, 60.0), rng.uniform(0.0, 360.0)
        a = geometry.camera_rotation(el, az, rect, upright="image")
        b = geometry.camera_rotation(el, az, rect, upright="looked_at")
        gaps.append(float(geometry.rotation_error(a, b)))
        offsets.append(float(np.hypot(cx - size / 2, cy - size / 2) / (size / 2)))
    return np.asarray(gaps), np.asarray(offsets)


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--boxes", type=int, default=500)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--size", type=int, default=512, help="image side, pixels")
    args = ap.parse_args(argv)
    gaps, offsets = readings_gap(args.boxes, args.seed, args.size)
    print(f"{args.boxes} boxes of 40-200 px in a {args.size}-px image, elevations 0-60 deg, seed {args.seed}")
    print(f"{'offset':>12} {'boxes':>6} {'median':>8} {'p90':>8} {'max':>8}")
    for lo, hi in ((0.0, 0.25), (0.25, 0.5), (0.5, 1.0), (1.0, 1.5), (0.0, 1.5)):
        m = (offsets >= lo) & (offsets < hi)
        if m.any():
            g = gaps[m]
            print(f"{f'{lo:.2f}-{hi:.2f}':>12} {int(m.sum()):>6} {np.median(g):>7.2f}° {np.percentile(g, 90):>7.2f}° {g.max():>7.2f}°")


if __name__ == "__main__":
    main()
