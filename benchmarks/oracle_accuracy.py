"""End-to-end accuracy of the estimator with the exact oracle backbone on rendered objects.

Prints one line per pair and a summary (median/max rotation error, accuracies, rows and seconds
per query). Example (the full-size run of the end-to-end test)::

    python benchmarks/oracle_accuracy.py --preset paper --objects procedural:0 procedural:1 procedural:2 duck \\
        --queries 4 -- backbone.lighting=lit

Anything after ``--`` is passed to ``Gen2SM.from_config`` as overrides (e.g. ``score=one_side``).
An object ``pybullet:PATH`` is a mesh file of ``pybullet_data`` (e.g. ``pybullet:bunny.obj``,
``pybullet:lego/lego.obj``). The README's held-out runs (the query elevation unknown; rolled queries
and views from below)::

    python benchmarks/oracle_accuracy.py --preset light --seed 4 --queries 4 --reference-elevation 5 45 \
        --query-elevation 0 60 --objects procedural:680000 procedural:680001 procedural:680002 \
        pybullet:random_urdfs/610/610.obj pybullet:random_urdfs/611/611.obj pybullet:random_urdfs/612/612.obj \
        pybullet:random_urdfs/613/613.obj -- n_views=16 backbone.latent_scale=0.1
    python benchmarks/oracle_accuracy.py --preset light --seed 7 --queries 4 --reference-elevation 5 45 \
        --query-elevation -45 75 --query-roll -45 45 --objects procedural:690000 ... pybullet:random_urdfs/623/623.obj \
        -- n_views=16 backbone.latent_scale=0.1 score=one_side roll=grid search.strategies.grid.schedule=sphere
"""

from __future__ import annotations

import argparse
import os
import sys

import torch

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))

from gen2sm.data.pairs import synthetic_pairs  # noqa: E402
from gen2sm.eval.synthetic import chance_baseline, no_change_errors, run_oracle_pairs, summarize  # noqa: E402


def _object(name: str) -> str:
    """A mesh name, with ``pybullet:PATH`` resolved to a file of ``pybullet_data``."""
    from gen2sm.data.meshes import pybullet_path

    return str(pybullet_path(name)) if name.startswith("pybullet:") else name


def main(argv: list[str] | None = None) -> None:
    argv = sys.argv[1:] if argv is None else argv
    overrides: list[str] = []
    if "--" in argv:
        i = argv.index("--")
        argv, overrides = argv[:i], argv[i + 1 :]
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--preset", default="paper")
    p.add_argument("--objects", nargs="+", default=["procedural:0", "procedural:1", "procedural:2", "duck"])
    p.add_argument("--queries", type=int, default=4, help="queries per object")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--reference-elevation", type=float, nargs=2, default=(15.0, 45.0), metavar=("LO", "HI"))
    p.add_argument("--query-elevation", type=float, nargs=2, default=(0.0, 60.0), metavar=("LO", "HI"))
    p.add_argument("--query-roll", type=float, nargs=2, default=None, metavar=("LO", "HI"),
                   help="turn each query camera about its optical axis by a roll uniform in [LO, HI] (use with roll=grid)")
    p.add_argument("--known-query-elevation", action="store_true",
                   help="start the search at the query's true elevation (default: the grid scans elevations)")
    args = p.parse_args(argv)
    torch.set_num_threads(args.threads)
    objects = [_object(o) for o in args.objects]
    pairs = synthetic_pairs(objects, args.queries, seed=args.seed, reference_elevation=tuple(args.reference_elevation),
                            query_elevation=tuple(args.query_elevation),
                            query_roll=None if args.query_roll is None else tuple(args.query_roll))
    print(f"preset={args.preset} overrides={overrides}")
    print(f"{'object':>14} {'ref(el,az)':>14} {'query(el,az)':>14} {'roll':>6} {'d_az':>6} {'err_rot':>8} {'err_el':>7} "
          f"{'err_az':>7} {'err_roll':>8} {'rows':>6} {'s':>6}", flush=True)

    def line(r) -> None:
        pr = r.pair
        print(
            f"{os.path.basename(pr.object):>14} {pr.reference[0]:6.1f},{pr.reference[1]:6.1f} {pr.query[0]:6.1f},{pr.query[1]:6.1f} "
            f"{pr.query_roll:6.1f} {pr.azimuth_difference:6.1f} {r.rotation_error:8.2f} {r.elevation_error:7.2f} "
            f"{r.azimuth_error:7.2f} {r.roll_error:8.2f} {r.rows:6d} {r.seconds:6.1f}", flush=True
        )

    results = run_oracle_pairs(pairs, preset=args.preset, overrides=overrides, on_result=line,
                               known_query_elevation=args.known_query_elevation)
    s = summarize(results)
    print("summary: " + ", ".join(f"{k}={v:.3g}" for k, v in s.items()))
    chance, p_value = chance_baseline(results, threshold=5.0)
    still = sorted(no_change_errors(results))
    print(f"baselines on the same pairs: random azimuth acc@5 = {chance:.3g} (p of the estimate's acc@5 against it: {p_value:.2g}); "
          f"no change median = {still[len(still) // 2]:.3g}°, max = {still[-1]:.3g}°")


if __name__ == "__main__":
    main()
