"""Elevation estimation (One-2-3-45, ``elevation=one2345``) with the exact oracle backbone, and its end-to-end cost.

Part 1 (always): renders ``--views`` images of each object at elevations drawn uniformly in
[0°, 60°] (seeded) and prints the one2345 estimate of each image's looked-at elevation next to the
truth, with two trivial baselines on the same images: a constant 30° guess and One-2-3-45's fallback
45°.

Part 2 (``--pairs N``): renders the objects as a folder-format dataset and runs ``gen2sm eval`` on
its first N pairs twice — with the known elevations, and with no elevation known (both images'
elevations from one2345) — and prints both medians (the acceptance: the second within 2× of the
first). Example, the acceptance run of issue 10::

    python benchmarks/elevation_accuracy.py --views 2 --pairs 12

The default objects are procedural seeds 600000.. (never used for training or tuning) and the duck.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import tempfile
import time
import warnings

import numpy as np
import torch

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))

from gen2sm.backbones.oracle import OracleBackbone  # noqa: E402
from gen2sm.data.synthetic import Renderer, load_mesh  # noqa: E402
from gen2sm.elevation import One2345Elevation  # noqa: E402
from gen2sm.images import load_view  # noqa: E402

#: held out: procedural seeds 600000.. were never looked at while one2345 was developed (that used
#: seeds 200001..200010; 500000.. were looked at once, with an earlier version)
DEFAULT_OBJECTS = [f"procedural:{600000 + i}" for i in range(10)] + ["duck"]


def elevation_table(objects: list[str], views: int, seed: int, repeats: int, options: dict | None = None) -> dict:
    rng = np.random.default_rng(seed)
    est = One2345Elevation(repeats=repeats, **(options or {}))
    rows = []
    for name in objects:
        oracle = OracleBackbone(name)
        with Renderer(load_mesh(name), size=128) as r:
            for _ in range(views):
                el, az = float(rng.uniform(0.0, 60.0)), float(rng.uniform(0.0, 360.0))
                view = load_view(r.render(el, az))
                truth = view.meta["looked_at_viewpoint"]["elevation"]
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore", RuntimeWarning)
                    found = est.estimate(oracle, view)
                rows.append({"object": name, "truth": truth, "estimate": found.elevation, "error": abs(found.elevation - truth),
                             "fallback": found.details["fallback"], "seconds": found.seconds})
                print(f"{name:>18}  truth {truth:5.1f}°  one2345 {found.elevation:5.1f}°  error {rows[-1]['error']:5.1f}°"
                      f"{'  (fallback)' if found.details['fallback'] else ''}  {found.seconds:.1f} s", flush=True)
    errs = [r["error"] for r in rows]
    out = {"images": len(rows), "median": statistics.median(errs), "mean": statistics.fmean(errs), "max": max(errs),
           "within5": float(np.mean(np.asarray(errs) < 5.0)), "fallbacks": sum(r["fallback"] for r in rows),
           "baseline_30_median": statistics.median(abs(r["truth"] - 30.0) for r in rows),
           "baseline_45_median": statistics.median(abs(r["truth"] - 45.0) for r in rows), "rows": rows}
    print(f"\n{len(rows)} images: one2345 median {out['median']:.1f}°, mean {out['mean']:.1f}°, max {out['max']:.1f}°, "
          f"{out['within5']:.0%} within 5°, {out['fallbacks']} fallbacks; constant 30°: median {out['baseline_30_median']:.1f}°, "
          f"constant 45°: median {out['baseline_45_median']:.1f}°")
    return out


def end_to_end(objects: list[str], views: int, seed: int, pairs: int, config: str, overrides: list[str],
               offset: float | None = None) -> dict:
    from gen2sm.data.folder import render_folder_dataset
    from gen2sm.eval.report import read_results
    from gen2sm.eval.runner import run_eval

    res = {}
    with tempfile.TemporaryDirectory() as tmp:
        render_folder_dataset(objects, views, os.path.join(tmp, "data"), seed=seed)
        est_extra = ["elevation=one2345", "elevation.repeats=1", *([f"elevation.offset={offset}"] if offset else [])]
        for mode, extra, known in (("known", [], True), ("one2345", est_extra, False)):
            start = time.perf_counter()
            path = run_eval(os.path.join(tmp, "data"), os.path.join(tmp, f"{mode}.jsonl"), config,
                            ["backbone=oracle", *overrides, *extra], known_elevations=known, limit=pairs, progress=False,
                            include_self=False)
            _, rows = read_results(path)
            errs = [r["rotation_error"] for r in rows]
            el = [abs(r["elevation_error"]) for r in rows if r.get("elevation_error") is not None]
            ref_el = [abs(r["reference_elevation_error"]) for r in rows if r.get("reference_elevation_error") is not None]
            res[mode] = {"pairs": len(rows), "median": statistics.median(errs), "max": max(errs),
                         "acc15": float(np.mean(np.asarray(errs) <= 15)), "acc30": float(np.mean(np.asarray(errs) <= 30)),
                         "query_elevation_median": statistics.median(el) if el else None,
                         "reference_elevation_median": statistics.median(ref_el) if ref_el else None,
                         "seconds_per_pair": (time.perf_counter() - start) / len(rows)}
    print(f"\nend to end ({config} {' '.join(['backbone=oracle', *overrides])}, first {pairs} pairs, self-pairs dropped):")
    print(f"{'elevations':>12} {'pairs':>6} {'median':>8} {'max':>8} {'acc@15':>7} {'acc@30':>7} {'ref. el. err':>12} {'query el. err':>13} {'s/pair':>7}")
    for mode, r in res.items():
        print(f"{mode:>12} {r['pairs']:>6} {r['median']:>7.2f}° {r['max']:>7.2f}° {r['acc15']:>7.0%} {r['acc30']:>7.0%} "
              f"{r['reference_elevation_median'] or 0:>11.2f}° {r['query_elevation_median'] or 0:>12.2f}° {r['seconds_per_pair']:>7.1f}")
    ratio = res["one2345"]["median"] / max(res["known"]["median"], 1e-9)
    print(f"median with no elevation known / with the elevations known: {ratio:.2f}")
    res["ratio"] = ratio
    return res


def main(argv: list[str] | None = None) -> None:
    argv = sys.argv[1:] if argv is None else argv
    overrides: list[str] = []
    if "--" in argv:
        i = argv.index("--")
        argv, overrides = argv[:i], argv[i + 1 :]
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--objects", nargs="+", default=DEFAULT_OBJECTS)
    ap.add_argument("--views", type=int, default=2, help="images per object")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--repeats", type=int, default=1, help="one2345 repeats (the oracle is deterministic: 1)")
    ap.add_argument("--offset", type=float, default=None, help="one2345's view offset, degrees (default: its own)")
    ap.add_argument("--pairs", type=int, default=0, help="also run gen2sm eval on this many pairs, with and without known elevations")
    ap.add_argument("--config", default="light")
    ap.add_argument("--json", default=None, metavar="FILE", help="write the figures here")
    args = ap.parse_args(argv)
    torch.set_num_threads(min(2, os.cpu_count() or 1))
    options = {} if args.offset is None else {"offset": args.offset}
    out = {"elevation": elevation_table(args.objects, args.views, args.seed, args.repeats, options)}
    if args.pairs:
        out["end_to_end"] = end_to_end(args.objects, max(args.views, 3), args.seed, args.pairs, args.config,
                                       overrides or ["score=one_side", "search=grid_cma_sgd"], args.offset)
    if args.json:
        with open(args.json, "w") as f:
            json.dump(out, f, indent=1)


if __name__ == "__main__":
    main()
