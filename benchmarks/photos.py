"""Photos without masks, and the peers beside the method: automatic masks, the essential baseline, two-side started from it.

Held-out textured objects (``procedural:950000+``: nothing was tuned on them; ``--objects``) are
rendered at ``--size`` px and composited onto a background without alpha (noise, stripes or a crop
of matplotlib's sample photo, one kind per object in turn, :mod:`gen2sm.data.backgrounds`), the
reference at a seeded viewpoint and ``--queries`` queries around it: the k-th query's viewpoint
change is drawn in its own band (``--bands``, e.g. ``0 40 90 180``: as many small changes as large
ones, where matching works and where it fails). Pairs and backgrounds are fixed by ``--seed``
before any result. Rows, each on the same pairs:

* ``two-side, true mask`` — the ``--preset`` (default ``fast``) on the degradation oracle
  (``--strength``, default 1; the query's true elevation given to the search), each image's true
  mask given;
* ``two-side, auto mask`` — the same with ``mask="auto"`` (GrabCut, no weights): the accuracy lost
  to segmentation; a refused mask is a miss;
* ``essential`` — the essential-matrix baseline alone on the auto-masked images
  (:class:`gen2sm.eval.baseline.InitializerEstimator`, what ``gen2sm eval --method essential`` runs;
  a refusal is a miss), and ``essential, true mask`` on the images with their true masks;
* ``two-side + essential`` — the auto-mask two-side run with ``initializer=essential``, starting
  from its proposal without the coarse grid when its inlier share reaches ``--skip-when-confident``
  (rows saved), else adding it to the coarse round (``--matcher``: the matcher of both essential
  rows, default ``sift+flow``);
* ``random azimuth`` (at the true elevation, as the search knows it) and ``no change``.

For each row it prints acc@15, acc@30, the median error, the refusals, rows and seconds per pair, the
masks' IoU with the true masks (per pair the worse of its two, averaged; each pair's two values are
in ``results.json`` as ``mask_iou``: reference, query),
overall and per viewpoint-change band, and writes ``results.json``/``table.md`` to ``--out``;
per-pair results go to ``--out/runs/<row>[.<k>of<n>].json`` after every object (``--shard K/N``
splits the objects over processes; a rerun resumes). Example (the README's figures)::

    python benchmarks/photos.py --objects 16 --queries 3 --out benchmarks/results/photos/oracle_s1
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
import statistics
import sys
import time
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))
os.environ.setdefault("PYOPENGL_PLATFORM", "egl")

from gen2sm import geometry  # noqa: E402
from gen2sm.data.backgrounds import BACKGROUNDS, composite, textured_background  # noqa: E402
from gen2sm.data.pairs import SyntheticPair  # noqa: E402
from gen2sm.masks import iou  # noqa: E402
from gen2sm.eval.metrics import random_azimuth_errors  # noqa: E402
from gen2sm.eval.runner import REFUSED_ERROR  # noqa: E402

ROWS = ("two-side, true mask", "two-side, auto mask", "essential", "essential, true mask", "two-side + essential")


def photo_pairs(objects: list[str], queries: int, bands: list[float], seed: int) -> list[tuple[SyntheticPair, str]]:
    """``(pair, background kind)`` for each object's queries: the k-th query's viewpoint change in band ``k mod len(bands)``.

    The reference elevation is uniform in [15, 45], its azimuth uniform; a query's camera direction is the
    reference's turned by an angle uniform in its band about a random axis, kept within elevations [0, 60]
    (redrawn otherwise).
    """
    rng = np.random.default_rng(seed)
    out = []
    for i, obj in enumerate(objects):
        kind = BACKGROUNDS[i % len(BACKGROUNDS)]
        ref = (float(rng.uniform(15.0, 45.0)), float(rng.uniform(0.0, 360.0)), 1.8)
        for k in range(queries):
            lo, hi = bands[k % (len(bands) - 1)], bands[k % (len(bands) - 1) + 1]
            while True:
                angle = float(rng.uniform(lo, hi))
                d_el = float(rng.uniform(-1.0, 1.0)) * angle
                d_az = math.copysign(math.sqrt(max(angle**2 - d_el**2, 0.0)), rng.uniform(-1, 1)) / max(
                    math.cos(math.radians(ref[0])), 0.2)
                q = (ref[0] + d_el, (ref[1] + d_az) % 360.0, 1.8)
                if 0.0 <= q[0] <= 60.0:
                    break
            out.append((SyntheticPair(obj, ref, q), kind))
    return out


def _change(pair: SyntheticPair) -> float:
    return float(geometry.rotation_error(pair.gt_rotation(), torch.eye(3, dtype=torch.float64)))


def _view(renderer, viewpoint, background: np.ndarray, mask: str):
    """``(view, IoU of its mask with the true one)``: a composited render loaded with the true mask or ``mask="auto"``
    (raises MaskRefused), the true elevation given."""
    from gen2sm.images import load_view

    render = renderer.render(*viewpoint)
    photo = dataclasses.replace(render, image=composite(render, background))
    view = load_view(photo, mask=render.mask if mask == "true" else "auto")
    return view.with_elevation(view.meta["looked_at_viewpoint"]["elevation"]), iou(view.original["mask"], render.mask)


def _row_setups(plain, essential, started) -> tuple:
    """(row, estimator, mask) of every row."""
    return (("two-side, true mask", plain, "true"), ("two-side, auto mask", plain, "auto"), ("essential", essential, "auto"),
            ("essential, true mask", essential, "true"), ("two-side + essential", started, "auto"))


def run_object(obj: str, group: list[tuple[SyntheticPair, str]], args, rows: tuple[str, ...]) -> dict[str, list[dict]]:
    """Every row's pairs of one object."""
    from gen2sm import Gen2SM
    from gen2sm.data.synthetic import Renderer, load_mesh
    from gen2sm.eval.baseline import InitializerEstimator
    from gen2sm.initializers import EssentialInitializer
    from gen2sm.masks import MaskRefused

    track = ["backbone=oracle", f"backbone.mesh={obj}", f"backbone.degradation={args.strength:g}", "backbone.resolution=16",
             "backbone.render_size=64", "backbone.latent_scale=0.05", "progress=false", *args.overrides]
    plain = Gen2SM.from_config(args.preset, track)
    started = Gen2SM.from_config(args.preset, [*track, "initializer=essential", f"initializer.matcher={args.matcher}",
                                               f"search.strategies.grid.skip_when_confident={args.skip_when_confident}"],
                                 backbone=plain.backbone)
    essential = InitializerEstimator(EssentialInitializer(matcher=args.matcher))
    kind = group[0][1]
    rng = np.random.default_rng([args.seed, int(obj.split(":")[-1])])
    out: dict[str, list[dict]] = {r: [] for r in rows}
    with Renderer(load_mesh(obj), size=args.size) as renderer:
        backgrounds = [textured_background(kind, rng, args.size) for _ in range(1 + len(group))]
        ref_vp = group[0][0].reference
        refs, ious = {}, {}
        for m in ("true", "auto"):
            try:
                refs[m], ious[m] = _view(renderer, ref_vp, backgrounds[0], m)
            except MaskRefused as exc:
                refs[m] = exc
        states = {}
        for name, est, m in _row_setups(plain, essential, started):
            if name in rows and not isinstance(refs[m], Exception):
                states[name] = est.prepare_reference(refs[m])
        for j, (pair, _) in enumerate(group):
            queries, query_ious = {}, {}
            for m in ("true", "auto"):
                try:
                    queries[m], query_ious[m] = _view(renderer, pair.query, backgrounds[1 + j], m)
                except MaskRefused as exc:
                    queries[m] = exc
            for name, est, m in _row_setups(plain, essential, started):
                if name not in rows:
                    continue
                rec = {"object": obj, "background": kind, "reference": list(pair.reference), "query": list(pair.query),
                       "viewpoint_change": _change(pair), "refused": None, "rows": 0, "seconds": 0.0, "skipped_grid": False}
                rec["mask_iou"] = [round(d[m], 4) if m in d else None for d in (ious, query_ious)]  # reference, query
                bad = refs[m] if isinstance(refs[m], Exception) else queries[m] if isinstance(queries[m], Exception) else None
                if bad is not None:
                    rec.update(refused=f"mask: {bad}", rotation_error=REFUSED_ERROR)
                else:
                    t0 = time.perf_counter()
                    pose = est.estimate(states[name], queries[m])
                    rec["seconds"] = time.perf_counter() - t0
                    rec["rows"] = int(pose.rows)
                    if pose.refused is not None:
                        rec.update(refused=pose.refused, rotation_error=REFUSED_ERROR)
                    else:
                        rec["rotation_error"] = float(geometry.rotation_error(pose.rotation, pair.gt_rotation()))
                        rec["skipped_grid"] = bool((pose.initializer or {}).get("skipped_grid", False))
                out[name].append(rec)
    return out


def summary(pairs: list[dict], bands: list[float]) -> dict:
    """acc@15/30, median, refusals, rows and seconds per pair, overall and per band."""
    def one(ps: list[dict]) -> dict:
        if not ps:
            return {"pairs": 0}
        e = np.array([p["rotation_error"] for p in ps])
        return {"pairs": len(ps), "acc15": float((e <= 15).mean()), "acc30": float((e <= 30).mean()), "median": float(np.median(e)),
                "refused": sum(p["refused"] is not None for p in ps), "rows": float(np.mean([p["rows"] for p in ps])),
                "seconds": float(np.mean([p["seconds"] for p in ps])), "skipped_grid": sum(bool(p.get("skipped_grid")) for p in ps),
                "mask_iou": _mask_iou(ps)}
    return _splits(pairs, bands, one)


def _mask_iou(ps: list[dict]) -> float | None:
    """The mean over pairs of the worse of a pair's two masks' IoU with the true masks (a refused mask counts 0);
    ``None`` for pairs from before the IoU was recorded."""
    if not ps or any("mask_iou" not in p for p in ps):
        return None
    return float(np.mean([min(0.0 if v is None else v for v in p["mask_iou"]) for p in ps]))


def _splits(pairs: list[dict], bands: list[float], one) -> dict:
    """``one(pairs)`` over all pairs (``"all"``), each viewpoint-change band (``"lo-hi"``) and each background kind."""
    out = {"all": one(pairs)}
    for lo, hi in zip(bands[:-1], bands[1:]):
        out[f"{lo:g}-{hi:g}"] = one([p for p in pairs if lo <= p["viewpoint_change"] < hi])
    for kind in BACKGROUNDS:
        out[kind] = one([p for p in pairs if p["background"] == kind])
    return out


def _stem(row: str) -> str:
    """A row's file name in ``--out/runs`` (without the shard and ``.json``)."""
    return row.replace(" ", "_").replace(",", "").replace("+", "plus")


def baselines(pairs: list[dict], bands: list[float]) -> dict[str, dict]:
    """Random azimuth (at the true elevation; its expected accuracies over 720 azimuths, the median of all their
    errors) and no change (the reference's own viewpoint: the error is the viewpoint change), on the same pairs."""
    by_id = {id(p): random_azimuth_errors(p["reference"][0], p["query"][0],  # once per pair, shared by every split
                                          SyntheticPair(p["object"], tuple(p["reference"]), tuple(p["query"])).gt_rotation(), 720).numpy()
             for p in pairs}

    def rand(ps: list[dict]) -> dict:
        if not ps:
            return {"pairs": 0}
        errs = [by_id[id(p)] for p in ps]
        return {"pairs": len(ps), "acc15": float(np.mean([(e <= 15).mean() for e in errs])),
                "acc30": float(np.mean([(e <= 30).mean() for e in errs])), "median": float(np.median(np.concatenate(errs))),
                "refused": 0, "rows": 0.0, "seconds": 0.0, "skipped_grid": 0}

    random_row = _splits(pairs, bands, rand)
    none = [{**{k: v for k, v in p.items() if k != "mask_iou"}, "rotation_error": p["viewpoint_change"], "refused": None,
             "rows": 0, "seconds": 0.0} for p in pairs]
    return {"random azimuth": random_row, "no change": summary(none, bands)}


def table(results: dict[str, dict], bands: list[float]) -> str:
    keys = [f"{lo:g}-{hi:g}" for lo, hi in zip(bands[:-1], bands[1:])]
    head = ("| row | pairs | acc@15 | acc@30 | median | refused | rows/pair | s/pair | mask IoU | "
            + " | ".join(f"acc@30 δ {k}° (median)" for k in keys) + " |")
    lines = [head, "|" + "---|" * (9 + len(keys))]
    for name, s in results.items():
        a = s["all"]
        iou = a.get("mask_iou")
        cells = [name, str(a["pairs"]), f"{100 * a['acc15']:.0f}%", f"{100 * a['acc30']:.0f}%", f"{a['median']:.1f}°",
                 str(a["refused"]), f"{a['rows']:.0f}", f"{a['seconds']:.2f}", "–" if iou is None else f"{iou:.3f}"]
        for k in keys:
            b = s.get(k, {"pairs": 0})
            cells.append("–" if not b["pairs"] else f"{100 * b['acc30']:.0f}% ({b['median']:.1f}°, n={b['pairs']})")
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> dict:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--objects", type=int, default=16)
    p.add_argument("--queries", type=int, default=3)
    p.add_argument("--first", type=int, default=950000, help="first procedural seed (held out)")
    p.add_argument("--bands", type=float, nargs="+", default=[0.0, 40.0, 90.0, 180.0], help="viewpoint-change band edges, degrees")
    p.add_argument("--size", type=int, default=256, help="side of the renders (the photos)")
    p.add_argument("--preset", default="fast")
    p.add_argument("--strength", type=float, default=1.0, help="the oracle's degradation s")
    p.add_argument("--skip-when-confident", type=float, default=0.6)
    p.add_argument("--matcher", default="sift+flow", help="the essential rows' matcher (gen2sm.matching: sift, flow, sift+flow)")
    p.add_argument("--rows", nargs="+", default=list(ROWS), choices=list(ROWS))
    p.add_argument("--seed", type=int, default=30)
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--shard", default=None, metavar="K/N")
    p.add_argument("--out", default="benchmarks/results/photos/oracle_s1")
    p.add_argument("--report-only", action="store_true", help="only build the tables from --out/runs")
    p.add_argument("overrides", nargs="*", help="extra config overrides for every two-side row")
    args = p.parse_args(argv)
    torch.set_num_threads(args.threads)
    objects = [f"procedural:{args.first + i}" for i in range(args.objects)]
    pairs = photo_pairs(objects, args.queries, args.bands, args.seed)
    out = Path(args.out)
    (out / "runs").mkdir(parents=True, exist_ok=True)
    mine = objects
    suffix = ""
    if args.shard:
        k, n = (int(v) for v in args.shard.split("/"))
        mine, suffix = objects[k::n], f".{k}of{n}"
    runs: dict[str, list[dict]] = {}
    for r in args.rows:
        path = out / "runs" / f"{_stem(r)}{suffix}.json"
        runs[r] = json.loads(path.read_text())["pairs"] if path.exists() else []
    if not args.report_only:
        for obj in mine:
            if all(any(q["object"] == obj for q in runs[r]) for r in args.rows):
                continue
            group = [(sp, kind) for sp, kind in pairs if sp.object == obj]
            got = run_object(obj, group, args, tuple(args.rows))
            for r in args.rows:
                runs[r] = [q for q in runs[r] if q["object"] != obj] + got[r]
                path = out / "runs" / f"{_stem(r)}{suffix}.json"
                tmp = path.with_suffix(".tmp")
                tmp.write_text(json.dumps({"row": r, "pairs": runs[r]}, indent=1))
                tmp.replace(path)
            e = {r: [round(q["rotation_error"], 1) for q in got[r]] for r in args.rows}
            print(f"{obj} ({group[0][1]}): " + "; ".join(f"{r}: {v}" for r, v in e.items()), flush=True)
    # the report: every shard's pairs
    every: dict[str, list[dict]] = {r: [] for r in args.rows}
    for r in args.rows:
        stem = _stem(r)
        for path in sorted((out / "runs").glob(f"{stem}*.json")):
            if path.name == f"{stem}.json" or path.name[len(stem):].startswith("."):
                every[r] += json.loads(path.read_text())["pairs"]
    order = {(sp.object, tuple(sp.query)): i for i, (sp, _) in enumerate(pairs)}
    for r in every:
        every[r] = sorted({(q["object"], tuple(q["query"])): q for q in every[r] if (q["object"], tuple(q["query"])) in order}.values(),
                          key=lambda q: order[(q["object"], tuple(q["query"]))])
    results = {r: summary(v, args.bands) for r, v in every.items() if v}
    base = next((v for v in every.values() if v), [])
    results.update(baselines(base, args.bands))
    text = table(results, args.bands)
    meta = {"objects": args.objects, "queries": args.queries, "first": args.first, "bands": args.bands, "size": args.size,
            "preset": args.preset, "strength": args.strength, "skip_when_confident": args.skip_when_confident, "matcher": args.matcher, "seed": args.seed,
            "overrides": args.overrides}
    (out / "results.json").write_text(json.dumps({"meta": meta, "summary": results, "pairs": every}, indent=1))
    (out / "table.md").write_text(text)
    print(text)
    medians = {r: statistics.median([q["rotation_error"] for q in v]) for r, v in every.items() if v}
    print("medians:", {k: round(v, 1) for k, v in medians.items()})
    return results


if __name__ == "__main__":
    main()
