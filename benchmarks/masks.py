"""Automatic masks against the true masks: held-out renders composited onto photo-like backgrounds.

For ``--objects`` held-out procedural objects (``procedural:930000+``: nothing was tuned on them),
one render each at a seeded viewpoint, composited onto each background kind of
:mod:`gen2sm.data.backgrounds` (no alpha, no white), it prints per kind the mean and the 10th
percentile of the IoU of the automatic mask (``--masker``, default GrabCut) with the true mask, the
share at IoU ≥ 0.85, the refusals (counted as IoU 0), and the seconds per image; beside them, for a
masker with several candidates (GrabCut's seeds), the best candidate's IoU (what a perfect choice
between them would give: is a miss the choice's or the seeds'?), and the IoU of a trivial mask, the
centred box covering the true mask's area (what "no segmentation" gives).
JSON with ``--out``. Example::

    python benchmarks/masks.py --objects 40 --out benchmarks/results/masks/tuning_930000_seed0.json
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))
os.environ.setdefault("PYOPENGL_PLATFORM", "egl")

from gen2sm.data.backgrounds import BACKGROUNDS, composite, textured_background  # noqa: E402
from gen2sm.masks import MaskRefused, build_masker, iou  # noqa: E402


def centred_box(shape: tuple[int, int], area: int) -> np.ndarray:
    """A centred square of about ``area`` pixels: the mask one would use without segmenting."""
    h, w = shape
    side = max(1, min(h, w, int(round(area ** 0.5))))
    m = np.zeros(shape, bool)
    y0, x0 = (h - side) // 2, (w - side) // 2
    m[y0:y0 + side, x0:x0 + side] = True
    return m


def best_candidate(masker, image: np.ndarray, mask: np.ndarray) -> float | None:
    """The best IoU among a multi-seed masker's candidates (:meth:`GrabCutMasker.candidates`): what a perfect
    choice between them would give; ``None`` for another masker, or an image the masker shrinks first."""
    if not hasattr(masker, "candidates") or max(image.shape[:2]) > getattr(masker, "max_side", 0):
        return None
    return max((iou(m, mask) for _, m in masker.candidates(image)), default=0.0)


def main(argv: list[str] | None = None) -> dict:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--objects", type=int, default=40)
    p.add_argument("--first", type=int, default=930000, help="first procedural seed (held out)")
    p.add_argument("--size", type=int, default=160)
    p.add_argument("--masker", default="grabcut")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", default=None)
    args = p.parse_args(argv)
    from gen2sm.data.synthetic import Renderer, procedural_object

    rng = np.random.default_rng(args.seed)
    masker = build_masker(args.masker)
    rows: dict[str, dict[str, list]] = {k: {"iou": [], "box": [], "seconds": [], "refused": [], "best_candidate": []}
                                        for k in BACKGROUNDS}
    for i in range(args.objects):
        with Renderer(procedural_object(args.first + i), size=args.size) as renderer:
            render = renderer.render(float(rng.uniform(0, 60)), float(rng.uniform(0, 360)))
        for kind in BACKGROUNDS:
            image = composite(render, textured_background(kind, rng, args.size))
            t = time.perf_counter()
            try:
                found, refused = iou(masker(image), render.mask), None
            except MaskRefused as exc:
                found, refused = 0.0, str(exc)
            rows[kind]["seconds"].append(time.perf_counter() - t)
            rows[kind]["iou"].append(found)
            rows[kind]["refused"].append(refused)
            rows[kind]["box"].append(iou(centred_box(render.mask.shape, int(render.mask.sum())), render.mask))
            rows[kind]["best_candidate"].append(best_candidate(masker, image, render.mask))
    summary = {}
    print(f"{args.masker} masks of {args.objects} held-out objects (procedural:{args.first}+), {args.size} px\n")
    print("| background | images | mean IoU | 10th pct | IoU >= 0.85 | refused | s/image | best candidate (mean IoU) "
          "| centred box (mean IoU) |")
    print("|---|---|---|---|---|---|---|---|---|")
    for kind, r in rows.items():
        v = np.asarray(r["iou"])
        best = None if any(b is None for b in r["best_candidate"]) else float(np.mean(r["best_candidate"]))
        s = {"images": len(v), "mean_iou": float(v.mean()), "p10_iou": float(np.percentile(v, 10)),
             "share_085": float((v >= 0.85).mean()), "refused": sum(x is not None for x in r["refused"]),
             "seconds": float(np.mean(r["seconds"])), "best_candidate_mean_iou": best, "box_mean_iou": float(np.mean(r["box"]))}
        summary[kind] = s
        print(f"| {kind} | {s['images']} | {s['mean_iou']:.3f} | {s['p10_iou']:.3f} | {100 * s['share_085']:.0f}% | "
              f"{s['refused']} | {s['seconds']:.3f} | {'–' if best is None else f'{best:.3f}'} | {s['box_mean_iou']:.3f} |")
    if args.out:
        os.makedirs(os.path.dirname(os.path.abspath(args.out)), exist_ok=True)
        with open(args.out, "w") as f:
            json.dump({"args": vars(args), "summary": summary, "rows": rows}, f, indent=1)
    return summary


if __name__ == "__main__":
    main()
