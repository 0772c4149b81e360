"""How well a rolled query, turned back by its true roll, is framed like the upright query.

The roll search (``roll=grid``) prepares the query again for every candidate de-roll
(:meth:`gen2sm.images.View.rolled`); the framing (the look-at warp's bbox) comes from the turned
mask. At the true de-roll the prepared image should be the upright render's, and any difference
is noise in the roll search's loss. For every pair of the same pair set as
``benchmarks/oracle_accuracy.py`` (``--objects``, ``--queries``, ``--seed`` and the ranges) this
renders the query upright and rolled, turns the rolled one back with each turned-mask rule
(``--sigmas``: the Gaussian prefilter of :data:`gen2sm.images.ROLL_MASK_SIGMA` in pixels, 0 the
nearest-pixel rule) and prints, per rule, how many bbox sides differ from the upright one's (pixels
summed) and the mean squared difference of the two prepared images as the oracle's latents
(``--resolution`` px, ``--latent-scale``; the loss's units). Example (the 2026-12-23 comparison)::

    python benchmarks/roll_framing.py --seed 41 --objects procedural:780000 procedural:780001 \\
        procedural:780002 pybullet:random_urdfs/650/650.obj --sigmas 0 0.3 0.4 0.5 0.6 0.7 0.8 1.2
"""

from __future__ import annotations

import argparse
import os
import sys

import numpy as np
import torch

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))  # the benchmarks' own _pair_set
os.environ.setdefault("PYOPENGL_PLATFORM", "egl")

from gen2sm import images, load_view  # noqa: E402
from _pair_set import add_pair_set_arguments, pair_set  # noqa: E402


def main(argv: list[str] | None = None) -> dict:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    add_pair_set_arguments(p)
    p.add_argument("--sigmas", type=float, nargs="+", default=[0.0, images.ROLL_MASK_SIGMA])
    p.add_argument("--render-size", type=int, default=128)
    p.add_argument("--resolution", type=int, default=32)
    p.add_argument("--latent-scale", type=float, default=0.1)
    p.add_argument("--threads", type=int, default=2)
    args = p.parse_args(sys.argv[1:] if argv is None else argv)
    if any(s < 0 for s in args.sigmas):
        p.error("--sigmas must be >= 0 (0: nearest pixels)")
    torch.set_num_threads(args.threads)
    from gen2sm.backbones.oracle import OracleBackbone

    pairs = pair_set(args)
    oracles: dict[str, OracleBackbone] = {}
    rows = []
    saved = images.ROLL_MASK_SIGMA
    try:
        for pair in pairs:
            if pair.object not in oracles:
                oracles[pair.object] = OracleBackbone(pair.object, resolution=args.resolution, render_size=args.render_size,
                                                      latent_scale=args.latent_scale)
            oracle = oracles[pair.object]
            latent = lambda v: oracle.encode_target(v.image[None].float())[0]  # noqa: E731
            upright = load_view(oracle.renderer.render(*pair.query))
            rolled = oracle.renderer.render(*pair.query, roll=pair.query_roll)
            row = {"object": pair.object, "elevation": pair.query[0], "roll": pair.query_roll, "rules": {}}
            for sigma in args.sigmas:
                images.ROLL_MASK_SIGMA = sigma
                back = load_view(rolled).rolled(-pair.query_roll)
                offset = back.K[0, 2].item() - upright.K[0, 2].item()  # the canvas's shift: whole pixels
                sides = np.abs(np.array(back.bbox) - np.array(upright.bbox) - round(offset)).astype(int)
                row["rules"][sigma] = {"bbox_pixels_off": int(sides.sum()),
                                       "mse": float(((latent(back) - latent(upright)) ** 2).mean())}
            rows.append(row)
            cells = "  ".join(f"{r['bbox_pixels_off']:2d} px {r['mse']:.2e}" for r in row["rules"].values())
            print(f"{pair.object:>34} el {pair.query[0]:6.1f} roll {pair.query_roll:6.1f}  {cells}", flush=True)
    finally:
        images.ROLL_MASK_SIGMA = saved
    summary = {}
    for sigma in args.sigmas:
        off = [r["rules"][sigma]["bbox_pixels_off"] for r in rows]
        mse = [r["rules"][sigma]["mse"] for r in rows]
        summary[sigma] = {"bbox_pixels_off": int(sum(off)), "pairs_framed_alike": int(sum(o == 0 for o in off)),
                          "median_mse": float(np.median(mse)), "mean_mse": float(np.mean(mse)), "max_mse": float(np.max(mse))}
        s = summary[sigma]
        rule = "nearest pixels" if sigma == 0 else f"sigma {sigma:g} px"
        print(f"{rule:>16}: {s['bbox_pixels_off']} bbox pixels off over {4 * len(rows)} sides, {s['pairs_framed_alike']} of "
              f"{len(rows)} pairs framed alike; mse median {s['median_mse']:.3g}, mean {s['mean_mse']:.3g}, max {s['max_mse']:.3g}")
    return {"pairs": rows, "summary": summary}


if __name__ == "__main__":
    main()
