"""CPU timing of the exact UNet savings (gen2sm.backbones.unet_savings) against the plain diffusers call.

On the real-size random Zero123 (859.5 M-parameter UNet, the real cost), in one run and side by side:
``predict_noise`` of ``--rows`` rows (default 4) with

* ``plain``: the diffusers call (the defaults on a CPU);
* ``single``: single-token cross-attention (a);
* ``prefix/k``: the shared camera-independent prefix (b), the rows in groups of ``k`` sharing
  ``(x_t, t, c_concat)`` (``k = rows``: one input at ``rows`` viewpoints; ``k = 1``: nothing to
  share, the cost of the search for duplicates);
* ``both/k``: (a) and (b).

Every configuration is timed ``--repeats`` times, interleaved (one round runs each configuration
once, in order), after one untimed warm-up round; the table gives the median seconds, the ratio
plain / configuration (> 1: the saving pays) and the max abs difference to the plain output on the
same rows (and relative to its max abs).

    OMP_NUM_THREADS=2 python benchmarks/unet_savings.py --threads 2          # real size, ~5-10 min on 2 cores
    python benchmarks/unet_savings.py --size tiny --repeats 2                # smoke test, seconds

``--pack`` times the engine's packing instead (``TwoSideScore(pack_blocks=True)``: the two-side
score's two directions filled into the same model calls) on a two-side objective over ``--views``
random intermediate views of the same random model: one candidate scored on every view (the search
stage, no gradient, ``chunk_rows = 2 × views``: 2 calls unpacked, 1 packed) and its
loss-and-gradient on every other view (a refinement try, ``grad_chunk_rows = views``: 2 calls
against 1), each plain (one block per call) against packed, with the relative difference of the
losses and gradients:

    OMP_NUM_THREADS=2 python benchmarks/unet_savings.py --pack --threads 2   # real size, ~10 min on 2 cores
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time

import torch

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))

from gen2sm.backbones.base import Condition  # noqa: E402
from gen2sm.backbones.zero123 import Zero123Backbone  # noqa: E402


def rows_sharing(n: int, k: int, seed: int = 0):
    """``n`` rows in groups of ``k`` with the same (x_t, t, c_concat) and distinct cameras."""
    g = torch.Generator().manual_seed(seed)
    groups = torch.arange(n) // k
    m = int(groups.max()) + 1
    x = torch.randn(m, 4, 32, 32, generator=g)[groups]
    cond = Condition({"clip": torch.randn(m, 1, 768, generator=g), "concat": torch.randn(m, 4, 32, 32, generator=g)}).select(groups)
    t = torch.full((n,), 400, dtype=torch.int64)
    d_el, d_az = 0.3 * torch.randn(n, generator=g), torch.rand(n, generator=g) * 6.28
    return x, t, cond, d_el, d_az, torch.zeros(n)


def pack_objectives(bb: Zero123Backbone, views: int, seed: int = 0):
    """Two two-side objectives (plain and packed) of one random query against ``views`` random intermediate
    views of ``bb``, with chunk sizes that make a candidate's rows two calls unpacked and one packed."""
    from gen2sm.scores import TwoSideScore
    from gen2sm.scores.state import IntermediateViews
    from gen2sm.scores.two_side import TwoSideObjective

    g = torch.Generator().manual_seed(seed)
    lat = (4, 32, 32)

    def cond(n: int) -> Condition:
        return Condition({"clip": torch.randn(n, 1, 768, generator=g), "concat": torch.randn(n, *lat, generator=g)})

    el, az = 10.0 + 50.0 * torch.rand(views, generator=g, dtype=torch.float64), 360.0 * torch.rand(views, generator=g, dtype=torch.float64)
    iv = IntermediateViews(el, az, torch.zeros(views, 3, 8, 8, dtype=torch.uint8), torch.randn(views, *lat, generator=g), cond(views),
                           [{} for _ in range(views)])
    q_cond, q_x0 = cond(1), torch.randn(1, *lat, generator=g)
    out = {}
    for pack in (False, True):
        score = TwoSideScore(n_samples=1, n_samples_refine=1, chunk_rows=2 * views, grad_chunk_rows=views, pack_blocks=pack)
        out[pack] = TwoSideObjective(score, bb, iv, q_cond, q_x0, "search")
    return out


def pack_main(args: argparse.Namespace) -> None:
    """The ``--pack`` table (module docstring)."""
    t0 = time.perf_counter()
    bb = Zero123Backbone.random(args.size, seed=0, dtype=args.dtype, single_token_attention=False)
    print(f"built {args.size} Zero123 ({sum(q.numel() for q in bb.unet.parameters()) / 1e6:.1f} M UNet parameters, {args.dtype}) "
          f"in {time.perf_counter() - t0:.0f} s; {torch.get_num_threads()} threads, torch {torch.__version__}")
    objs = pack_objectives(bb, args.views)
    el, az = torch.tensor([35.0]), torch.tensor([120.0])
    terms = list(range(0, args.views, 2))
    calls = {
        "search": (lambda f: f(el, az).reshape(1), 2 * args.views),
        "refine": (lambda f: torch.cat(f.stage("refine").value_and_grad(el, az, terms=terms)[:3]), 2 * len(terms)),
    }
    n_calls: dict[bool, int] = {False: 0, True: 0}
    predict, state = bb.predict_noise, {"pack": False}

    def counted(*a, **k):
        n_calls[state["pack"]] += 1
        return predict(*a, **k)

    bb.predict_noise = counted  # counts the model calls of each path
    ncalls = {}
    results = {k: {} for k in calls}
    times = {(k, p): [] for k in calls for p in (False, True)}
    for r in range(args.repeats + 1):  # round 0: warm-up (untimed)
        for kind, (fn, _) in calls.items():
            for pack in (False, True):
                state["pack"], before = pack, n_calls[pack]
                t = time.perf_counter()
                results[kind][pack] = fn(objs[pack]).detach().double()
                if r > 0:
                    times[(kind, pack)].append(time.perf_counter() - t)
                ncalls[(kind, pack)] = n_calls[pack] - before
        print(f"round {r}/{args.repeats} done" + (" (warm-up)" if r == 0 else ""), flush=True)
    print(f"\n{'evaluation':<10} {'rows':>4} {'calls plain/packed':>18} {'plain_s':>8} {'packed_s':>8} {'plain/packed':>12} {'rel_diff':>9}")
    for kind, (_, rows) in calls.items():
        plain, packed = (statistics.median(times[(kind, p)]) for p in (False, True))
        a, b = results[kind][False], results[kind][True]
        diff = float(((a - b).abs() / a.abs().clamp_min(1e-30)).max())
        c = f"{ncalls[(kind, False)]}/{ncalls[(kind, True)]}"
        print(f"{kind:<10} {rows:>4} {c:>18} {plain:8.2f} {packed:8.2f} {plain / packed:12.3f} {diff:9.1e}")


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--size", default="real", choices=["real", "tiny"])
    p.add_argument("--rows", type=int, default=4)
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--dtype", default="float32", choices=["float32", "bfloat16"])
    p.add_argument("--pack", action="store_true", help="time the packing of both directions into one call instead (docstring)")
    p.add_argument("--views", type=int, default=4, help="--pack: intermediate views of the objective (rows = 2 x views)")
    args = p.parse_args(argv)
    torch.set_num_threads(args.threads)
    if args.pack:
        if args.views < 2:
            p.error(f"--views must be at least 2, got {args.views}")
        return pack_main(args)
    n = args.rows
    t0 = time.perf_counter()
    bb = Zero123Backbone.random(args.size, seed=0, dtype=args.dtype, single_token_attention=False)
    print(f"built {args.size} Zero123 ({sum(q.numel() for q in bb.unet.parameters()) / 1e6:.1f} M UNet parameters, {args.dtype}) "
          f"in {time.perf_counter() - t0:.0f} s; {torch.get_num_threads()} threads, torch {torch.__version__}")
    ks = sorted({n, max(n // 2, 1), 1}, reverse=True)
    data = {k: rows_sharing(n, k) for k in ks}
    configs = [("plain", {}, n), ("single", {"single_token_attention": True}, n)]
    configs += [(f"prefix/{k}", {"share_prefix": True}, k) for k in ks]
    configs += [(f"both/{k}", {"single_token_attention": True, "share_prefix": True}, k) for k in ks if k > 1]
    off = {"single_token_attention": False, "share_prefix": False}

    def run(opts: dict, k: int) -> tuple[float, torch.Tensor]:
        bb.configure(**{**off, **opts})
        with torch.no_grad():
            t = time.perf_counter()
            out = bb.predict_noise(*data[k])
            return time.perf_counter() - t, out

    reference = {k: run({}, k)[1] for k in ks}  # the plain output of every row set (untimed)
    diffs = {}
    for name, opts, k in configs:  # warm-up round, and the differences
        diffs[name] = float((run(opts, k)[1] - reference[k]).abs().max())
    times: dict[str, list[float]] = {name: [] for name, _, _ in configs}
    for r in range(args.repeats):
        for name, opts, k in configs:
            times[name].append(run(opts, k)[0])
        print(f"round {r + 1}/{args.repeats} done", flush=True)
    plain = statistics.median(times["plain"])
    print(f"\n{'config':<10} {'rows':>4} {'inputs':>6} {'median_s':>9} {'plain/config':>12} {'max_abs_diff':>12} {'rel_diff':>9}")
    for name, _, k in configs:
        med = statistics.median(times[name])
        scale = float(reference[k].abs().max())
        print(f"{name:<10} {n:>4} {n // k:>6} {med:9.2f} {plain / med:12.3f} {diffs[name]:12.2e} {diffs[name] / scale:9.1e}")


if __name__ == "__main__":
    main()
