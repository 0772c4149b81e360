"""Denoiser rows per query for each preset and search: deterministic counts, so every change shows its cost.

Runs one query of the duck with the exact oracle backbone (cheap 16-px "latents"; the row counts
do not depend on the backbone: a candidate costs ``2 N M`` rows for the two-side score and ``M`` for
one-side, a gradient the rows of its forward pass) and prints, per configuration, the rows of the
search, of the refinement, in all, and the rotation error of that one query (not an accuracy
figure: one pair). ``--sgd-iterations N`` sets the steps of every search's SGD stage (4 by default,
``search/stage/sgd.yaml``) where it has one. Example::

    python benchmarks/rows_per_query.py --presets paper light fast --searches default grid_sgd grid_trust
"""

from __future__ import annotations

import argparse
import os
import sys

import torch

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))

from gen2sm import Gen2SM, geometry  # noqa: E402
from gen2sm.config import compose  # noqa: E402
from gen2sm.data.synthetic import Renderer, load_mesh  # noqa: E402
from gen2sm.images import load_view  # noqa: E402


def rows(preset: str, score: str, search: str | None, sgd_iterations: int | None = None) -> dict:
    with Renderer(load_mesh("duck"), size=64) as r:
        ref, query = load_view(r.render(30.0, 10.0)), load_view(r.render(25.0, 130.0))
    ref = ref.with_elevation(ref.meta["looked_at_viewpoint"]["elevation"])
    query = query.with_elevation(query.meta["looked_at_viewpoint"]["elevation"])
    overrides = ["backbone=oracle", "backbone.mesh=duck", "backbone.render_size=64", "backbone.resolution=16",
                 f"score={score}", "progress=false", *([f"search={search}"] if search else [])]
    if sgd_iterations is not None and "sgd" in compose(preset, overrides).search.get("strategies", {}):
        overrides.append(f"search.strategies.sgd.iterations={sgd_iterations}")
    est = Gen2SM.from_config(preset, overrides)
    state = est.prepare_reference(ref)
    pose = est.estimate(state, query)
    refine = sum(1 for e in pose.trace if not e.stage.startswith(("grid", "cma")))
    R_ref, R_query = (torch.tensor(v.meta["pose"], dtype=torch.float64)[:3, :3] for v in (ref, query))
    truth = R_query @ R_ref.T  # the renders' true cameras
    chosen = "+".join(type(s).__name__ for s in est.search.strategies)
    return {"preset": preset, "score": score, "search": search or f"default ({chosen})", "rows": pose.rows,
            "candidates": len(pose.trace), "refine_evaluations": refine,
            "error": float(geometry.rotation_error(pose.rotation, truth))}


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--presets", nargs="+", default=["paper", "light", "fast"])
    ap.add_argument("--scores", nargs="+", default=["two_side", "one_side"])
    ap.add_argument("--searches", nargs="+", default=["grid_sgd", "grid_cma_sgd", "grid_trust"],
                    help="search configs ('default': the preset's and score's own)")
    ap.add_argument("--sgd-iterations", type=int, default=None, help="steps of the SGD stage where a search has one (default: its own, 4)")
    ap.add_argument("--threads", type=int, default=min(2, os.cpu_count() or 1))
    args = ap.parse_args(argv)
    torch.set_num_threads(args.threads)
    print(f"{'preset':>7} {'score':>9} {'search':>14} {'rows/query':>11} {'candidates':>11} {'refine evals':>13} {'error (1 pair)':>15}")
    for preset in args.presets:
        for score in args.scores:
            for search in args.searches:
                r = rows(preset, score, None if search == "default" else search, args.sgd_iterations)
                print(f"{r['preset']:>7} {r['score']:>9} {r['search']:>14} {r['rows']:>11} {r['candidates']:>11} "
                      f"{r['refine_evaluations']:>13} {r['error']:>14.2f}°", flush=True)


if __name__ == "__main__":
    main()
