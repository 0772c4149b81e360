"""End-to-end accuracy of the estimator with the exact oracle backbone on rendered objects.

Prints one line per pair and a summary (median/max rotation error, accuracies, rows and seconds
per query). Example (the full-size run of the end-to-end test)::

    python benchmarks/oracle_accuracy.py --preset paper --objects procedural:0 procedural:1 procedural:2 duck \\
        --queries 4 -- backbone.lighting=lit

Anything after ``--`` is passed to ``Gen2SM.from_config`` as overrides (e.g. ``score=one_side``).
"""

from __future__ import annotations

import argparse
import os
import sys

import torch

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))

from gen2sm.data.pairs import synthetic_pairs  # noqa: E402
from gen2sm.eval.synthetic import run_oracle_pairs, summarize  # noqa: E402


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
    args = p.parse_args(argv)
    torch.set_num_threads(args.threads)
    pairs = synthetic_pairs(args.objects, args.queries, seed=args.seed)
    results = run_oracle_pairs(pairs, preset=args.preset, overrides=overrides)
    print(f"preset={args.preset} overrides={overrides}")
    print(f"{'object':>14} {'ref(el,az)':>14} {'query(el,az)':>14} {'d_az':>6} {'err_rot':>8} {'err_el':>7} {'err_az':>7} {'rows':>6} {'s':>6}")
    for r in results:
        pr = r.pair
        print(
            f"{pr.object:>14} {pr.reference[0]:6.1f},{pr.reference[1]:6.1f} {pr.query[0]:6.1f},{pr.query[1]:6.1f} "
            f"{pr.azimuth_difference:6.1f} {r.rotation_error:8.2f} {r.elevation_error:7.2f} {r.azimuth_error:7.2f} "
            f"{r.rows:6d} {r.seconds:6.1f}"
        )
    s = summarize(results)
    print("summary: " + ", ".join(f"{k}={v:.3g}" for k, v in s.items()))


if __name__ == "__main__":
    main()
