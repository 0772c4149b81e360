"""Two-side vs one-side vs generate-and-match at equal denoiser rows, on four tracks.

Tracks (pairs from :func:`gen2sm.data.pairs.synthetic_pairs`: reference elevation 15–45°, query
elevation 0–60°, azimuth differences stratified over 0–360°, 128-px lit renders):

* ``a`` — the shipped model's **training objects**, from viewpoints it never saw (``procedural:0..19``);
* ``b`` — **held-out procedural objects** (``procedural:100000+``), never trained on;
* ``c`` — the **pybullet_data meshes** (duck, bunny, teddy, mug, lego): out of distribution;
* ``d`` — the **degradation oracle** (``backbone=oracle backbone.degradation=s``) swept over ``s``:
  a simulation of generation error growing with the viewpoint change (``gen2sm.backbones.oracle``).

The search starts at the query's true elevation (as the official code starts from an elevation
estimate; ``--unknown-elevation`` scans elevations instead; ``--no-elevations`` estimates both the reference's and the query's with ``elevation=one2345``) and the random-azimuth baseline gets
the true elevation too. Methods, each with the official coarse-to-fine grid only (``search=grid``), so every candidate costs
the same number of denoiser rows ``R = 2 N M``:

* ``two_side`` — N intermediate views × M samples × 2 directions (plus the N generated views once
  per reference, reported separately);
* ``one_side`` — the query denoised from the reference with ``2 N M`` samples;
* ``generate_match`` — the reference generated at the candidate with ``N M`` DDIM steps and
  guidance 2 (``2 N M`` rows), compared with the query.

For each (track, method): accuracy at 15°/30°, median rotation error, the same for pairs whose
viewpoint change is at least 120°, a histogram of the azimuth error (12 bins of 30°), the accuracy
of a random-azimuth guess and the p-value of the observed acc@30 against it (exact Poisson-binomial),
the acc@30 and median error of a **"no change"** guess (the reference's own viewpoint: its error is the
viewpoint change δ itself), rows and seconds per query. Results go to ``--out`` (``results.json``, ``table.md``,
``histograms.png``) after every pair, so an interrupted run keeps what it measured. Example::

    python benchmarks/accuracy.py --tracks a b c d --objects 8 --queries 3 --out benchmarks/results/accuracy
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import time
from pathlib import Path

import torch

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))

from gen2sm.data.pairs import synthetic_pairs  # noqa: E402
from gen2sm.eval.synthetic import (  # noqa: E402
    PairResult,
    chance_baseline,
    error_histogram,
    run_pairs,
    summarize,
    viewpoint_change,
)

METHODS = ("two_side", "one_side", "generate_match")
PYBULLET_MESHES = ("duck", "bunny.obj", "teddy2_VHACD_CHs.obj", "objects/mug.obj", "lego/lego.obj")


def method_overrides(method: str, n_views: int, n_samples: int) -> list[str]:
    """Hydra overrides of a method at ``2 N M`` rows per candidate (grid search only)."""
    rows = 2 * n_views * n_samples
    common = ["search=grid", f"n_views={n_views}"]
    if method == "two_side":
        return [*common, "score=two_side", f"n_samples={n_samples}"]
    if method == "one_side":
        return [*common, "score=one_side", f"n_samples={rows}"]
    if method == "generate_match":
        return [*common, "score=generate_match", f"score.steps={rows // 2}", "score.guidance=2.0"]
    raise ValueError(f"unknown method {method!r}; known: {METHODS}")


def track_objects(track: str, n: int) -> list[str]:
    if track == "a":
        return [f"procedural:{i}" for i in range(min(n, 20))]
    if track == "b":
        return [f"procedural:{100000 + i}" for i in range(n)]
    if track == "c":
        from gen2sm.data.meshes import pybullet_path

        return [m if m == "duck" else str(pybullet_path(m)) for m in PYBULLET_MESHES[:n]]
    if track.startswith("d"):
        return [f"procedural:{100000 + i}" for i in range(n)]
    raise ValueError(f"unknown track {track!r}")


def summary(results: list[PairResult]) -> dict:
    s = summarize(results)
    large = [r for r in results if viewpoint_change(r.pair) >= 120.0]
    chance, p = chance_baseline(results, 30.0)
    out = {
        "pairs": len(results), "acc15": s["acc15"], "acc30": s["acc30"], "median": s["median"],
        "large_pairs": len(large),
        "large_acc30": sum(r.rotation_error < 30 for r in large) / len(large) if large else float("nan"),
        "large_median": statistics.median([r.rotation_error for r in large]) if large else float("nan"),
        "chance_acc30": chance, "p_value": p, "histogram": error_histogram(results),
        # "no change": the identity relative rotation, whose error is the viewpoint change itself
        "no_change_acc30": sum(viewpoint_change(r.pair) < 30 for r in results) / len(results),
        "no_change_median": statistics.median([viewpoint_change(r.pair) for r in results]),
        "rows_per_query": s["rows_per_query"], "seconds_per_query": s["seconds_per_query"],
    }
    return out


def write(out: Path, all_results: dict, meta: dict) -> None:
    out.mkdir(parents=True, exist_ok=True)
    rows, data = [], {"meta": meta, "runs": {}}
    for key, results in all_results.items():
        if not results:
            continue
        s = summary(results)
        data["runs"][key] = {"summary": s, "pairs": [
            {"object": r.pair.object, "reference": r.pair.reference, "query": r.pair.query, "estimate": [r.elevation, r.azimuth],
             "rotation_error": r.rotation_error, "viewpoint_change": viewpoint_change(r.pair), "rows": r.rows, "seconds": r.seconds}
            for r in results]}
        track, method = key.split("/")
        rows.append(
            f"| {track} | {method} | {s['pairs']} | {100 * s['acc15']:.0f}% | {100 * s['acc30']:.0f}% | {s['median']:.1f}° | "
            f"{s['large_pairs']} | {100 * s['large_acc30']:.0f}% | {s['large_median']:.1f}° | {100 * s['chance_acc30']:.0f}% | "
            f"{100 * s['no_change_acc30']:.0f}% / {s['no_change_median']:.0f}° | "
            f"{s['p_value']:.2g} | {' '.join(map(str, s['histogram']))} | {s['rows_per_query']:.0f} | {s['seconds_per_query']:.1f} |"
        )
    (out / "results.json").write_text(json.dumps(data, indent=1))
    header = (
        "| track | method | pairs | acc@15 | acc@30 | median | pairs δ≥120° | acc@30 δ≥120° | median δ≥120° | chance acc@30 | "
        "no change acc@30 / median | p (vs chance) | azimuth-error histogram (−180…180, 30° bins) | rows/query | s/query |\n"
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"
    )
    (out / "table.md").write_text(header + "\n" + "\n".join(rows) + "\n")
    try:
        _plot(out, data)
    except Exception as exc:  # a plotting problem must not lose the numbers
        print(f"(no histogram figure: {exc})")


def _plot(out: Path, data: dict) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    runs = data["runs"]
    tracks = sorted({k.split("/")[0] for k in runs})
    fig, axes = plt.subplots(1, len(tracks), figsize=(3.6 * len(tracks), 3), squeeze=False)
    centres = np.arange(-165, 180, 30)
    for ax, track in zip(axes[0], tracks):
        for j, method in enumerate(METHODS):
            key = f"{track}/{method}"
            if key in runs:
                ax.bar(centres + (j - 1) * 9, runs[key]["summary"]["histogram"], width=9, label=method)
        ax.set_title(f"track {track}", fontsize=9)
        ax.set_xlabel("azimuth error (°)")
        ax.set_xticks([-180, -90, 0, 90, 180])
    axes[0][0].set_ylabel("pairs")
    axes[0][0].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(out / "histograms.png", dpi=100)
    plt.close(fig)


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--tracks", nargs="+", default=["a", "b", "c", "d"])
    p.add_argument("--methods", nargs="+", default=list(METHODS), choices=METHODS)
    p.add_argument("--objects", type=int, default=6, help="objects per track")
    p.add_argument("--queries", type=int, default=3, help="queries per object")
    p.add_argument("--n-views", type=int, default=8, help="N (sets the rows per candidate, 2 N M)")
    p.add_argument("--samples", type=int, default=2, help="M")
    p.add_argument("--strengths", type=float, nargs="+", default=[0.0, 0.5, 1.0, 2.0], help="track d degradation strengths")
    p.add_argument("--model", default=None, help="tiny-model folder (default: the shipped one)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--unknown-elevation", action="store_true",
                   help="scan query elevations (default: start the grid at the true query elevation, as the official "
                   "code starts from an elevation estimate; the chance baseline also knows it)")
    p.add_argument("--no-elevations", action="store_true",
                   help="nobody knows any elevation: the reference's and the query's come from elevation=one2345 "
                   "(the chance and 'no change' baselines still use the true ones)")
    p.add_argument("--timestep-range", type=float, nargs=2, default=None, metavar=("LO", "HI"),
                   help="score timestep range as fractions of the schedule (default: the score config's, 0.4 0.43)")
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--out", default="benchmarks/results/accuracy")
    args = p.parse_args(argv)
    torch.set_num_threads(args.threads)
    from gen2sm.backbones.shipped import load_shipped
    from gen2sm.estimator import Gen2SM

    out = Path(args.out)
    tiny = load_shipped(args.model)
    meta = {"args": vars(args), "model": tiny.identity(), "started": time.strftime("%Y-%m-%d %H:%M:%S")}
    all_results: dict[str, list[PairResult]] = {}
    for track in args.tracks:
        objs = track_objects(track, args.objects)
        pairs = synthetic_pairs(objs, args.queries, seed=args.seed + ord(track[0]))
        variants = [(f"d{s:g}", s) for s in args.strengths] if track == "d" else [(track, None)]
        for name, strength in variants:
            for method in args.methods:
                key = f"{name}/{method}"
                all_results[key] = []
                overrides = ["progress=false", *method_overrides(method, args.n_views, args.samples)]
                if args.no_elevations:
                    overrides += ["elevation=one2345", *(["elevation.repeats=1"] if strength is not None else [])]
                if args.timestep_range:  # the shared knob (generate-and-match runs the whole sampler and ignores it)
                    overrides.append(f"timestep_range=[{args.timestep_range[0]},{args.timestep_range[1]}]")

                if strength is None:
                    def estimator(obj: str, overrides=overrides) -> Gen2SM:
                        return Gen2SM.from_config("demo", overrides, backbone=tiny)  # one loaded model for all
                else:
                    n = args.n_views
                    def estimator(obj: str, overrides=overrides, strength=strength, n=n) -> Gen2SM:
                        return Gen2SM.from_config("demo", [*overrides, "backbone=oracle", f"backbone.mesh={obj}",
                                                           f"backbone.degradation={strength}",
                                                           f"backbone.latent_scale={0.4 / n ** 0.5:.4f}"])

                t0 = time.time()

                def on_result(r: PairResult, key: str = key) -> None:
                    all_results[key].append(r)
                    write(out, all_results, meta)

                run_pairs(pairs, estimator, on_result=on_result,
                          known_query_elevation=not (args.unknown_elevation or args.no_elevations),
                          known_reference_elevation=not args.no_elevations)
                s = summary(all_results[key])
                print(f"{key:>22}: acc@30 {100 * s['acc30']:5.1f}%  median {s['median']:6.1f}°  "
                      f"δ≥120° acc@30 {100 * s['large_acc30']:5.1f}% (n={s['large_pairs']})  chance {100 * s['chance_acc30']:.0f}% "
                      f"no change {100 * s['no_change_acc30']:.0f}% "
                      f"p={s['p_value']:.2g}  {s['rows_per_query']:.0f} rows/q  {time.time() - t0:.0f} s", flush=True)
    write(out, all_results, meta)
    print((out / "table.md").read_text())


if __name__ == "__main__":
    main()
