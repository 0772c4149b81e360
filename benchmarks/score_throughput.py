"""Denoiser rows per second of the batched two-side score against a per-candidate loop.

Both evaluate the same candidates (the official coarse round: 3 elevations x 8 azimuths) on the
same reference state with a tiny randomly initialised Zero123 (every interface shape of the real
model, about 0.5 M parameters), in one process, side by side, and must agree on every loss:

* **batched** — gen2sm's objective: all candidates x intermediate views x samples in one call,
  chunked into ``--chunks`` rows per UNet call;
* **per-candidate loop** — the official code's structure: one objective call per candidate,
  ``bIV x M`` rows per UNet call (``--bivs``; the official default is bIV = 16).

    python benchmarks/score_throughput.py [--views 16] [--samples 2] [--chunks 32 128 512] [--bivs 1 16]

Prints rows/s of each and the ratios. Absolute numbers only mean something on a GPU with the real
model (``benchmarks/gpu_timing.py``).
"""

from __future__ import annotations

import argparse
import os
import sys
import time

import torch

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))

from gen2sm.backbones.zero123 import Zero123Backbone, random_components
from gen2sm.generators import BackboneGenerator
from gen2sm.images import load_view
from gen2sm.scores import TwoSideScore


def _image(seed: int):
    g = torch.Generator().manual_seed(seed)
    img = torch.ones(3, 128, 128)
    img[:, 30:100, 40:90] = torch.rand(3, 70, 50, generator=g)
    return img


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--views", type=int, default=16, help="intermediate views N")
    p.add_argument("--samples", type=int, default=2, help="samples M")
    p.add_argument("--chunks", type=int, nargs="+", default=[32, 128, 512], help="rows per UNet call, batched")
    p.add_argument("--bivs", type=int, nargs="+", default=[1, 16], help="views per UNet call, per-candidate loop")
    p.add_argument("--repeats", type=int, default=1)
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--device", default="cuda" if torch.cuda.is_available() else "cpu")
    args = p.parse_args(argv)
    torch.set_num_threads(args.threads)
    bb = Zero123Backbone.from_components(*random_components("tiny", seed=0)).to(args.device)
    gen = {"steps": 2, "guidance": 3.0, "eta": 1.0, "batch_size": 32}
    ref, query = load_view(_image(0), elevation=30.0), load_view(_image(1))
    state = TwoSideScore(generator=BackboneGenerator(n_views=args.views, generation=gen)).prepare_reference(bb, ref, 30.0)
    el = torch.tensor([e for e in (0.0, 30.0, 60.0) for _ in range(8)], dtype=torch.float64)
    az = torch.tensor([45.0 * i for _ in range(3) for i in range(8)], dtype=torch.float64)

    def sync() -> None:
        if args.device.startswith("cuda"):
            torch.cuda.synchronize()

    def run(chunk: int, per_candidate: bool) -> tuple[float, int, torch.Tensor]:
        score = TwoSideScore(generator=BackboneGenerator(n_views=args.views, generation=gen), n_samples=args.samples, chunk_rows=chunk)
        f = score.objective(bb, state, query)
        f(el[:1], az[:1])  # warm-up
        best = float("inf")
        for _ in range(args.repeats):
            rows0 = f.rows
            sync()
            t = time.perf_counter()
            if per_candidate:
                loss = torch.cat([f(el[i : i + 1], az[i : i + 1]) for i in range(el.numel())])
            else:
                loss = f(el, az)
            sync()
            best = min(best, time.perf_counter() - t)
        return best, f.rows - rows0, loss

    results = []
    for chunk in args.chunks:
        results.append((f"batched, {chunk} rows per call", *run(chunk, False)))
    for biv in args.bivs:
        results.append((f"per-candidate loop, bIV={biv} ({biv * args.samples} rows per call)", *run(biv * args.samples, True)))
    ref_loss = results[0][3]
    for name, _, _, loss in results:
        assert torch.allclose(loss, ref_loss, rtol=1e-4, atol=1e-7), f"{name}: the evaluations must agree"
    rows = results[0][2]
    print(f"device={args.device} threads={args.threads} N={args.views} M={args.samples} candidates={el.numel()} rows={rows} (tiny random Zero123)")
    for name, seconds, _, _ in results:
        print(f"{name:<48} {rows / seconds:9.0f} rows/s  {seconds:8.3f} s")
    best_batched = min(r[1] for r in results[: len(args.chunks)])
    for name, seconds, _, _ in results[len(args.chunks) :]:
        print(f"ratio best batched / {name}: {seconds / best_batched:.2f}x")


if __name__ == "__main__":
    main()
