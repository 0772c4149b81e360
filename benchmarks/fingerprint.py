"""Fixed-seed fingerprints of gen2sm's outputs, to show that a refactor changed nothing (or by how much).

Runs, on the CPU with nothing downloaded: every preset (``paper``, ``light``, ``fast`` with the tiny
random Zero123 at 4 intermediate views; ``demo`` as ``gen2sm demo`` runs it), the exact oracle on a
rendered pair, the intermediate views of each generator (``backbone``, ``zero123plus_tiny_random``,
``sv3d_tiny_random``), the automatic mask of a photo-like composite, and an oracle ``gen2sm eval`` on a
3-view folder dataset. Each output is recorded as exact numbers (poses, losses, rows) and SHA-256
digests of its tensors; ``--compare`` prints, per entry, whether two fingerprints agree bit for bit
and otherwise the largest difference.

    python benchmarks/fingerprint.py --out before.json            # ~4 minutes on 2 cores
    python benchmarks/fingerprint.py --out after.json
    python benchmarks/fingerprint.py --compare before.json after.json
"""

from __future__ import annotations

import argparse
import hashlib
import json
import math
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]


def _digest(t: Any) -> str:
    import numpy as np
    import torch

    a = t.detach().cpu().contiguous().numpy() if isinstance(t, torch.Tensor) else np.ascontiguousarray(t)
    return hashlib.sha256(a.tobytes() + str(a.dtype).encode() + str(a.shape).encode()).hexdigest()[:16]


def _pose(pose: Any) -> dict[str, Any]:
    return {"elevation": pose.elevation, "azimuth": pose.azimuth, "roll": getattr(pose, "roll", 0.0),
            "score": None if math.isnan(pose.score) else pose.score, "rows": pose.rows, "candidates": len(pose.trace),
            "rotation": _digest(pose.rotation), "trace": _digest(__import__("torch").tensor(
                [[c.elevation, c.azimuth, c.loss] for c in pose.trace], dtype=__import__("torch").float64))}


def _demo_views():
    from gen2sm.demo import demo_assets
    from gen2sm.images import load_view

    folder = demo_assets()
    reference = load_view(folder / "reference.png")
    query = load_view(folder / "query.png")
    return reference, query.with_elevation(query.meta["looked_at_viewpoint"]["elevation"])


def presets() -> dict[str, Any]:
    """paper, light and fast on the tiny random Zero123 (4 views), the reference at 30°."""
    from gen2sm import Gen2SM

    reference, query = _demo_views()
    out = {}
    for preset in ("paper", "light", "fast"):
        est = Gen2SM.from_config(preset, ["backbone=tiny_random", "n_views=4", "generator.generation.steps=2", "progress=false"])
        state = est.prepare_reference(reference, elevation=30.0)
        out[f"preset {preset}"] = {**_pose(est.estimate(state, query)), "views": _digest(state.views.images)}
    return out


def demo() -> dict[str, Any]:
    from gen2sm.demo import run_demo

    with tempfile.TemporaryDirectory() as d:
        r = run_demo(d, progress=False)
    return {"demo": {"estimate": r["estimate"], "rotation_error_deg": r["rotation_error_deg"], "rows": r["rows"],
                     "baselines": r["baselines"]}}


def oracle() -> dict[str, Any]:
    from gen2sm import Gen2SM, load_view
    from gen2sm.data.synthetic import Renderer

    with Renderer("procedural:2", size=96, lighting="flat") as r:
        ref, query = r.render(30.0, 0.0), r.render(40.0, 90.0)
    est = Gen2SM.from_config("light", ["backbone=oracle", "backbone.mesh=procedural:2", "backbone.lighting=flat",
                                       "backbone.render_size=96", "n_views=8", "progress=false"])
    state = est.prepare_reference(load_view(ref), elevation=30.0)
    return {"oracle light": _pose(est.estimate(state, load_view(query)))}


def generators() -> dict[str, Any]:
    from gen2sm import Gen2SM

    reference, _ = _demo_views()
    out = {}
    for name, steps in (("backbone", "generator.generation.steps=2"), ("zero123plus_tiny_random", "generator.steps=2"),
                        ("sv3d_tiny_random", "generator.steps=2")):
        est = Gen2SM.from_config("paper", ["backbone=tiny_random", f"generator={name}", steps, "n_views=4", "progress=false"])
        state = est.prepare_reference(reference, elevation=30.0)
        v = state.views
        out[f"generator {name}"] = {"views": _digest(v.images), "elevation": _digest(v.elevation), "azimuth": _digest(v.azimuth),
                                    "mean": float(v.images.double().mean())}
    return out


def masks() -> dict[str, Any]:
    """The automatic mask of a procedural object composited onto each of the benchmark's textured backgrounds."""
    import numpy as np

    from gen2sm.data.backgrounds import composite, textured_background
    from gen2sm.data.synthetic import Renderer, procedural_object
    from gen2sm.images import load_view

    rng = np.random.default_rng(0)
    with Renderer(procedural_object(910030), size=160) as r:
        render = r.render(30.0, 40.0)
    out = {}
    for kind in ("noise", "stripes", "photo"):
        view = load_view(composite(render, textured_background(kind, rng, 160)), mask="auto")
        out[f"mask auto {kind}"] = {"mask": _digest(view.original["mask"]), "pixels": int(view.original["mask"].sum()),
                                    "image": _digest(view.image), "bbox": list(view.bbox)}
    return out


def evaluation() -> dict[str, Any]:
    from gen2sm.data.folder import render_folder_dataset
    from gen2sm.eval.report import read_results
    from gen2sm.eval.runner import run_eval

    with tempfile.TemporaryDirectory() as d:
        render_folder_dataset(["procedural:200011"], 3, Path(d) / "data", size=64)
        out = run_eval(Path(d) / "data", Path(d) / "r.jsonl", "light",
                       ["backbone=oracle", "backbone.mesh=procedural:200011", "backbone.render_size=64", "n_views=4",
                        "score=one_side", "search=grid"], progress=False)
        _, rows = read_results(out)
    return {"eval oracle": {"rotation_errors": [r["rotation_error"] for r in rows], "rows": [r.get("rows") for r in rows]}}


PARTS = {"presets": presets, "oracle": oracle, "generators": generators, "masks": masks, "eval": evaluation, "demo": demo}


def _flat(d: Any, prefix: str = "") -> dict[str, Any]:
    if isinstance(d, dict):
        return {k2: v2 for k, v in d.items() for k2, v2 in _flat(v, f"{prefix}{k}.").items()}
    if isinstance(d, list):
        return {k2: v2 for i, v in enumerate(d) for k2, v2 in _flat(v, f"{prefix}{i}.").items()}
    return {prefix.rstrip("."): d}


def compare(a_path: str, b_path: str) -> int:
    """Print each entry's agreement; returns 0 when everything is bit-identical, 1 otherwise."""
    a, b = json.loads(Path(a_path).read_text()), json.loads(Path(b_path).read_text())
    a.pop("_meta", None), b.pop("_meta", None)
    status = 0
    for name in sorted(set(a) | set(b)):
        fa, fb = _flat(a.get(name, {})), _flat(b.get(name, {}))
        diffs = []
        for key in sorted(set(fa) | set(fb)):
            va, vb = fa.get(key), fb.get(key)
            if va == vb:
                continue
            if isinstance(va, (int, float)) and isinstance(vb, (int, float)):
                diffs.append(f"{key}: {va!r} -> {vb!r} (diff {abs(vb - va):.3g})")
            else:
                diffs.append(f"{key}: {va!r} -> {vb!r}")
        status |= bool(diffs)
        print(f"{name:28s} " + ("identical" if not diffs else "DIFFERS: " + "; ".join(diffs)))
    return status


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", help="write the fingerprint here (JSON)")
    parser.add_argument("--parts", nargs="+", choices=list(PARTS), default=list(PARTS), help="which outputs (default: all)")
    parser.add_argument("--threads", type=int, default=2, help="torch threads (default 2)")
    parser.add_argument("--compare", nargs=2, metavar=("A", "B"), help="compare two fingerprint files instead")
    args = parser.parse_args(argv)
    if args.compare:
        return compare(*args.compare)
    if not args.out:
        parser.error("--out or --compare is needed")
    import torch

    torch.set_num_threads(args.threads)
    found: dict[str, Any] = {}
    for name in args.parts:
        start = time.perf_counter()
        torch.manual_seed(0)
        found.update(PARTS[name]())
        print(f"{name}: {time.perf_counter() - start:.0f} s", file=sys.stderr)
    found["_meta"] = {"torch": torch.__version__, "parts": args.parts}
    Path(args.out).write_text(json.dumps(found, indent=1, sort_keys=True))
    print(f"fingerprint of {len(found) - 1} entries in {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
