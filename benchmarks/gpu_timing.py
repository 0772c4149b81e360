"""Seconds per query of a full ``estimate`` with real-size, randomly initialised Zero123 weights.

Random weights have exactly the real cost (same architecture: 859.5 M-parameter UNet, ViT-L/14,
the SD VAE), so this is a valid speed measurement without downloading anything. For each preset
(default ``paper`` and ``light``) it prepares one reference (generation of the N intermediate views:
DDIM 50 steps with guidance) and estimates ``--queries`` queries, then prints seconds for the
preparation and per query, denoiser rows per query and rows/s, and the peak GPU memory.

    python benchmarks/gpu_timing.py                      # on a GPU: real size, bf16
    python benchmarks/gpu_timing.py --size tiny --device cpu --dtype float32 --queries 1 -- n_views=4   # smoke test

Anything after ``--`` is passed as config overrides (e.g. ``grad_chunk_rows=16``).
"""

from __future__ import annotations

import argparse
import os
import sys
import time

import numpy as np
import torch

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))

from gen2sm import Gen2SM, load_view
from gen2sm.backbones.zero123 import Zero123Backbone
from gen2sm.config import compose, instantiate_node
from gen2sm.scores.base import Score
from gen2sm.search.base import SearchStrategy


def picture(seed: int) -> np.ndarray:
    """A textured blob on white (the content does not change the cost)."""
    rng = np.random.default_rng(seed)
    img = np.full((256, 256, 3), 255, np.uint8)
    yy, xx = np.mgrid[:256, :256]
    blob = ((yy - 128) / 90.0) ** 2 + ((xx - 120) / 70.0) ** 2 < 1.0
    img[blob] = rng.integers(0, 230, (int(blob.sum()), 3), dtype=np.uint8)
    return img


def main(argv: list[str] | None = None) -> None:
    argv = sys.argv[1:] if argv is None else argv
    overrides: list[str] = []
    if "--" in argv:
        i = argv.index("--")
        argv, overrides = argv[:i], argv[i + 1 :]
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--size", default="real", choices=["real", "tiny"])
    p.add_argument("--dtype", default="bfloat16", choices=["bfloat16", "float16", "float32"])
    p.add_argument("--device", default="cuda" if torch.cuda.is_available() else "cpu")
    p.add_argument("--presets", nargs="+", default=["paper", "light"])
    p.add_argument("--queries", type=int, default=2)
    p.add_argument("--gradient-checkpointing", action="store_true")
    args = p.parse_args(argv)
    cuda = args.device.startswith("cuda")

    def sync() -> None:
        if cuda:
            torch.cuda.synchronize()

    bb = Zero123Backbone.random(
        args.size, seed=0, dtype=args.dtype, device=args.device, gradient_checkpointing=args.gradient_checkpointing
    )
    n_params = sum(p.numel() for p in bb.unet.parameters())
    dev_name = torch.cuda.get_device_name() if cuda else "cpu"
    print(f"device={dev_name} dtype={args.dtype} size={args.size} unet_params={n_params / 1e6:.1f}M overrides={overrides}")
    reference = load_view(picture(0), elevation=30.0)
    queries = [load_view(picture(i + 1)) for i in range(args.queries)]
    print(f"{'preset':>8} {'N':>4} {'M':>3} {'prepare_s':>10} {'s/query':>9} {'rows/query':>11} {'rows/s':>9} {'peak_GiB':>9}")
    for preset in args.presets:
        cfg = compose(preset, ["backbone=tiny_random", "progress=false", *overrides])
        score, search = instantiate_node(cfg, "score", Score), instantiate_node(cfg, "search", SearchStrategy)
        est = Gen2SM(bb, score, search, progress=False)
        if cuda:
            torch.cuda.reset_peak_memory_stats()
        sync()
        t = time.perf_counter()
        state = est.prepare_reference(reference)
        sync()
        prep = time.perf_counter() - t
        est.estimate(state, queries[0])  # warm-up (kernels, caches)
        sync()
        t = time.perf_counter()
        rows = 0
        for q in queries:
            rows += est.estimate(state, q).rows
        sync()
        per_query = (time.perf_counter() - t) / len(queries)
        peak = torch.cuda.max_memory_allocated() / 2**30 if cuda else float("nan")
        print(
            f"{preset:>8} {score.generator.n_views:>4} {score.n_samples:>3} {prep:10.1f} {per_query:9.2f} {rows / len(queries):11.0f} "
            f"{rows / len(queries) / per_query:9.0f} {peak:9.1f}"
        )


if __name__ == "__main__":
    main()
