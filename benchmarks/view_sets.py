"""What a view set is worth: the two-side score with Zero123++'s, SV3D's and Fibonacci view sets.

On the degradation oracle (``backbone=oracle backbone.degradation=s``: a simulated generation
error that grows with the viewpoint change, ``gen2sm.backbones.oracle``), the scoring backbone
generates the reference's intermediate views at the viewpoints of each view set
(``generator=backbone generator.layout=...``), so view sets are compared apart from who draws them:

* ``zero123plus_v1.2`` — Zero123++'s fixed 6 views (absolute elevations 20°/−10°, azimuths 30°…330°);
* ``sv3d_orbit`` — an SV3D-style 21-frame orbit at the reference's elevation;
* ``fibonacci_N`` — the paper's Fibonacci hemisphere, N = 6, 21 and 64;

beside ``one_side`` (no intermediate views: the query denoised from the reference) and the trivial
baselines on the same pairs: a random azimuth (the true elevation known, as the search knows it) and
"no change" (the reference's own viewpoint: its error is the viewpoint change itself).

Every method searches with the official coarse-to-fine grid only (``search=grid``), started at the
query's true elevation (as the official code starts from an elevation estimate), M samples per
term; rows per query are reported. The pairs are the accuracy benchmark's track d
(``benchmarks/accuracy.py``: held-out procedural objects, seed fixed before any result). Results go to
``--out`` after every pair (``results.json``, ``table.md``; ``layouts.png`` at the end). Example::

    python benchmarks/view_sets.py --objects 8 --queries 3 --strengths 0 1 --out benchmarks/results/view_sets
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import os
import sys
import time
from pathlib import Path

import torch

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))

from gen2sm.data.pairs import synthetic_pairs  # noqa: E402
from gen2sm.eval.synthetic import PairResult, run_pairs, viewpoint_change  # noqa: E402

#: view set name -> overrides of generator=backbone
VIEW_SETS = {
    "zero123plus_v1.2": ["generator.layout=zero123plus_v1.2"],
    "sv3d_orbit": ["generator.layout=sv3d_orbit"],
    "fibonacci_6": ["n_views=6"],
    "fibonacci_21": ["n_views=21"],
    "fibonacci_64": ["n_views=64"],
}
METHODS = (*VIEW_SETS, "one_side")


def _accuracy_module():
    spec = importlib.util.spec_from_file_location("gen2sm_bench_accuracy", Path(__file__).with_name("accuracy.py"))
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)  # type: ignore[union-attr]
    return mod


def overrides(method: str, strength: float, n_samples: int, one_side_samples: int, latent_scale: float) -> list[str]:
    """The Hydra overrides of one method at one degradation strength."""
    common = ["progress=false", "search=grid", "backbone=oracle", f"backbone.degradation={strength}",
              f"backbone.latent_scale={latent_scale}"]
    if method == "one_side":
        return [*common, "score=one_side", f"n_samples={one_side_samples}"]
    return [*common, "score=two_side", f"n_samples={n_samples}", *VIEW_SETS[method]]


def write(out: Path, runs: dict[str, list[PairResult]], meta: dict, summary) -> str:
    """Write ``results.json`` and ``table.md``; return the table."""
    out.mkdir(parents=True, exist_ok=True)
    data: dict = {"meta": meta, "runs": {}}
    lines = ["| s | method | views | pairs | acc@15 | acc@30 | median | acc@30 δ≥120° | rows/query | s/query |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    baselines: dict[str, dict] = {}
    for key, results in runs.items():
        if not results:
            continue
        s = summary(results)
        strength, method = key.split("/")
        data["runs"][key] = {"summary": s, "pairs": [
            {"object": r.pair.object, "reference": r.pair.reference, "query": r.pair.query, "estimate": [r.elevation, r.azimuth],
             "rotation_error": r.rotation_error, "viewpoint_change": viewpoint_change(r.pair), "rows": r.rows}
            for r in results]}
        views = "—" if method == "one_side" else str(meta["views"].get(method, "?"))
        lines.append(f"| {strength} | {method} | {views} | {s['pairs']} | {100 * s['acc15']:.0f}% | {100 * s['acc30']:.0f}% | "
                     f"{s['median']:.1f}° | {100 * s['large_acc30']:.0f}% ({s['large_pairs']}) | {s['rows_per_query']:.0f} | "
                     f"{s['seconds_per_query']:.1f} |")
        baselines.setdefault(strength, s)
    for strength, s in baselines.items():
        lines.append(f"| {strength} | random azimuth | — | {s['pairs']} | — | {100 * s['chance_acc30']:.0f}% | — | — | 0 | — |")
        lines.append(f"| {strength} | no change | — | {s['pairs']} | — | {100 * s['no_change_acc30']:.0f}% | "
                     f"{s['no_change_median']:.1f}° | 0% | 0 | — |")
    table = "\n".join(lines) + "\n"
    (out / "results.json").write_text(json.dumps(data, indent=1))
    (out / "table.md").write_text(table)
    return table


def plot_layouts(out: Path, reference_elevation: float = 30.0) -> Path:
    """``layouts.png``: where each view set's views sit (azimuth relative to the reference, absolute elevation)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from gen2sm.generators.layouts import layout

    sets = {"Zero123++ v1.2 (6)": layout("zero123plus_v1.2", reference_elevation),
            f"SV3D orbit at {reference_elevation:g}° (21)": layout("sv3d_orbit", reference_elevation),
            "Fibonacci 6": layout("fibonacci", reference_elevation, 6), "Fibonacci 21": layout("fibonacci", reference_elevation, 21),
            "Fibonacci 64": layout("fibonacci", reference_elevation, 64)}
    fig, axes = plt.subplots(1, len(sets), figsize=(3.0 * len(sets), 2.6), sharey=True)
    for ax, (name, (el, az)) in zip(axes, sets.items()):
        ax.scatter(az.numpy(), el.numpy(), s=12)
        ax.scatter([0.0], [reference_elevation], marker="*", s=80, c="red", label="reference")
        ax.set_title(name, fontsize=9)
        ax.set_xlim(0, 360)
        ax.set_xticks([0, 90, 180, 270, 360])
        ax.set_ylim(-30, 90)
        ax.set_xlabel("azimuth (°)")
    axes[0].set_ylabel("elevation (°)")
    axes[0].legend(fontsize=7, loc="upper right")
    fig.tight_layout()
    out.mkdir(parents=True, exist_ok=True)
    fig.savefig(out / "layouts.png", dpi=100)
    plt.close(fig)
    return out / "layouts.png"


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--objects", type=int, default=8)
    p.add_argument("--queries", type=int, default=3)
    p.add_argument("--strengths", type=float, nargs="+", default=[0.0, 1.0])
    p.add_argument("--methods", nargs="+", default=list(METHODS), choices=METHODS)
    p.add_argument("--samples", type=int, default=1, help="M, samples per term of the two-side score")
    p.add_argument("--one-side-samples", type=int, default=42, help="one-side's samples (42 = two-side's rows per candidate at N = 21, M = 1)")
    p.add_argument("--latent-scale", type=float, default=0.1, help="the oracle's latent scale (the grid's argmin does not depend on it)")
    p.add_argument("--resolution", type=int, default=32, help="the oracle's pixel-latent side")
    p.add_argument("--render-size", type=int, default=96, help="side of the oracle's (and the queries') renders")
    p.add_argument("--seed", type=int, default=0, help="the pairs' seed (track d of benchmarks/accuracy.py: seed + ord('d'))")
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--out", default="benchmarks/results/view_sets")
    args = p.parse_args(argv)
    torch.set_num_threads(args.threads)
    from gen2sm.estimator import Gen2SM
    from gen2sm.generators.layouts import layout

    acc = _accuracy_module()
    objs = acc.track_objects("d", args.objects)
    pairs = synthetic_pairs(objs, args.queries, seed=args.seed + ord("d"))
    views = {m: int(layout(o[0].split("=")[1], 30.0)[0].numel()) if o[0].startswith("generator.layout") else int(o[0].split("=")[1])
             for m, o in VIEW_SETS.items()}
    meta = {"args": vars(args), "views": views, "started": time.strftime("%Y-%m-%d %H:%M:%S")}
    out = Path(args.out)
    runs: dict[str, list[PairResult]] = {}
    for strength in args.strengths:
        for method in args.methods:
            key = f"{strength:g}/{method}"
            runs[key] = []
            ov = overrides(method, strength, args.samples, args.one_side_samples, args.latent_scale)

            def estimator(obj: str, ov=ov) -> Gen2SM:
                return Gen2SM.from_config("light", [*ov, f"backbone.mesh={obj}", f"backbone.resolution={args.resolution}",
                                                  f"backbone.render_size={args.render_size}"])

            def on_result(r: PairResult, key: str = key) -> None:
                runs[key].append(r)
                write(out, runs, meta, acc.summary)

            t0 = time.time()
            run_pairs(pairs, estimator, on_result=on_result, known_query_elevation=True)
            s = acc.summary(runs[key])
            print(f"{key:>22}: acc@30 {100 * s['acc30']:5.1f}%  median {s['median']:6.1f}°  {s['rows_per_query']:.0f} rows/q  "
                  f"{time.time() - t0:.0f} s", flush=True)
    print(write(out, runs, meta, acc.summary))
    print(f"view layouts: {plot_layouts(out)}")


if __name__ == "__main__":
    main()
