"""Seconds per query and peak memory of a full ``estimate``, real-size random Zero123 weights, with and without each UNet saving.

Random weights have exactly the real cost (same architecture: 859.5 M-parameter UNet, ViT-L/14,
the SD VAE), so this is a valid speed measurement without downloading anything. One prepared
script for one GPU (about 8 minutes with the defaults, ``--budget-s``):

* for each preset (``paper``, ``light``, ``fast``; one that does not compose is skipped with a note)
  it prepares one reference (the N intermediate views: DDIM 50 steps with guidance) with every
  saving off, then, on the same backbone and state, times ``--queries`` queries for each
  configuration: ``base`` (every saving off), ``single`` (single-token cross-attention),
  ``prefix`` (the shared camera-independent prefix), ``channels_last``, ``pack`` (the score's
  ``pack_blocks``: both directions of the two-side score in the same model calls),
  ``eager_all`` (those four), then ``compile`` (``torch.compile``, ``--compile-mode``; the gradient calls of the refinement run
  eager unless ``--compile-grad``) and ``all`` (the four and compile); before the first compiled
  configuration one ``grad_chunk_rows`` call compares the compiled output and camera gradients
  with eager ones (``compile_grad_check`` in the JSON: on a CPU, inductor's gradients were wrong);
  see :mod:`gen2sm.backbones.unet_savings` and :class:`gen2sm.backbones.zero123.Zero123Backbone`;
* on a GPU an eager configuration is warmed up by one no-grad call of ``chunk_rows`` rows and one
  gradient call of ``grad_chunk_rows`` rows; a compiled one by a whole query (every shape compiles
  on its first call: ``warmup_s``);
* it reports seconds per query, denoiser rows per query, rows/s, the peak GPU memory of the timed
  queries (``torch.cuda.max_memory_allocated``) and the memory estimate of
  :func:`gen2sm.backbones.memory.row_memory` next to it;
* the eager configurations of every preset run first, then the compiled ones; ``--budget-s``
  stops starting a configuration whose expected time (its preset's ``base`` time, plus
  ``--compile-estimate-s`` for a compiled one) would end past the budget: it is listed as skipped;
* everything goes to ``--out`` (JSON: device name, torch/diffusers versions, every figure; default
  ``benchmarks/results/gpu_timing.json`` at real size, the temporary directory for ``--size tiny``).

    python benchmarks/gpu_timing.py                      # on a GPU: real size, bf16, ~8 min
    python benchmarks/gpu_timing.py --size tiny --device cpu --dtype float32 --queries 1   # CPU smoke test

On a CPU (a smoke run) only ``base`` and ``eager_all`` run unless ``--configs`` names others. Anything after
``--`` is passed as config overrides (e.g. ``grad_chunk_rows=16``).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import tempfile
import time

import numpy as np
import torch

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))

from gen2sm import Gen2SM, load_view  # noqa: E402
from gen2sm.backbones.base import Condition  # noqa: E402
from gen2sm.backbones.memory import GB, row_memory  # noqa: E402
from gen2sm.backbones.zero123 import Zero123Backbone  # noqa: E402
from gen2sm.config import compose, instantiate_node  # noqa: E402
from gen2sm.scores.base import Score  # noqa: E402
from gen2sm.search.base import SearchStrategy  # noqa: E402

OFF = {"single_token_attention": False, "share_prefix": False, "channels_last": False, "compile": False}
EAGER = {
    "base": {},
    "single": {"single_token_attention": True},
    "prefix": {"share_prefix": True},
    "channels_last": {"channels_last": True},
    "pack": {"pack_blocks": True},
    "eager_all": {"single_token_attention": True, "share_prefix": True, "channels_last": True, "pack_blocks": True},
}
#: options of the score, not of the backbone (set on the score before the timed queries)
SCORE_OPTIONS = ("pack_blocks",)


def backbone_options(opts: dict) -> dict:
    """``opts`` without the score's options (what ``Zero123Backbone.configure`` takes)."""
    return {k: v for k, v in opts.items() if k not in SCORE_OPTIONS}


COMPILED = {"compile": {"compile": True}, "all": {**EAGER["eager_all"], "compile": True}}
DEFAULT_OUT = os.path.join(os.path.dirname(os.path.abspath(__file__)), "results", "gpu_timing.json")


def picture(seed: int) -> np.ndarray:
    """A textured blob on white (the content does not change the cost)."""
    rng = np.random.default_rng(seed)
    img = np.full((256, 256, 3), 255, np.uint8)
    yy, xx = np.mgrid[:256, :256]
    blob = ((yy - 128) / 90.0) ** 2 + ((xx - 120) / 70.0) ** 2 < 1.0
    img[blob] = rng.integers(0, 230, (int(blob.sum()), 3), dtype=np.uint8)
    return img


def main(argv: list[str] | None = None) -> dict:
    argv = sys.argv[1:] if argv is None else argv
    overrides: list[str] = []
    if "--" in argv:
        i = argv.index("--")
        argv, overrides = argv[:i], argv[i + 1 :]
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--size", default="real", choices=["real", "tiny"])
    p.add_argument("--dtype", default="bfloat16", choices=["bfloat16", "float16", "float32"])
    p.add_argument("--device", default="cuda" if torch.cuda.is_available() else "cpu")
    p.add_argument("--presets", nargs="+", default=["paper", "light", "fast"])
    p.add_argument("--configs", nargs="+", default=None, choices=[*EAGER, *COMPILED],
                   help="configurations to time (default: all; on a CPU base and eager_all)")
    p.add_argument("--queries", type=int, default=1, help="timed queries per configuration")
    p.add_argument("--compile-mode", default="default", help="torch.compile mode of the compiled configurations")
    p.add_argument("--compile-backend", default="inductor", help="torch.compile backend (e.g. aot_eager for a quick CPU check)")
    p.add_argument("--compile-estimate-s", type=float, default=150.0, help="expected compilation time, for the budget guard")
    p.add_argument("--compile-grad", action="store_true",
                   help="compile the gradient calls too (default: they run eager; see Zero123Backbone's compile)")
    p.add_argument("--no-check-compile-grad", dest="check_compile_grad", action="store_false",
                   help="skip the compiled-against-eager gradient check before the first compiled configuration")
    p.add_argument("--budget-s", type=float, default=450.0, help="start no configuration expected to end after this many seconds")
    p.add_argument("--gradient-checkpointing", action="store_true")
    p.add_argument("--out", default=None, help=f"JSON file (default: {os.path.relpath(DEFAULT_OUT)} at real size, a file in "
                   "the temporary directory for --size tiny, so smoke runs never overwrite the GPU figures)")
    args = p.parse_args(argv)
    if args.out is None:
        args.out = DEFAULT_OUT if args.size == "real" else os.path.join(tempfile.gettempdir(), "gen2sm_gpu_timing_tiny.json")
    start = time.perf_counter()
    cuda = args.device.startswith("cuda")
    configs = args.configs or ([*EAGER, *COMPILED] if cuda else ["base", "eager_all"])
    if not cuda and args.configs is None:
        print("note: on a CPU (a smoke run) only base and eager_all are timed (name others in --configs)")

    compile_opts = {"mode": args.compile_mode, "backend": args.compile_backend}

    def elapsed() -> float:
        return time.perf_counter() - start

    def sync() -> None:
        if cuda:
            torch.cuda.synchronize()

    import diffusers

    bb = Zero123Backbone.random(args.size, seed=0, dtype=args.dtype, device=args.device,
                                gradient_checkpointing=args.gradient_checkpointing, **OFF)
    n_params = sum(q.numel() for q in bb.unet.parameters())
    dev_name = torch.cuda.get_device_name() if cuda else "cpu"
    report: dict = {
        "device": dev_name, "torch": torch.__version__, "diffusers": diffusers.__version__,
        "cuda": torch.version.cuda if cuda else None, "dtype": args.dtype, "size": args.size,
        "unet_params_M": round(n_params / 1e6, 1), "overrides": overrides, "queries": args.queries,
        "compile_mode": args.compile_mode, "compile_backend": args.compile_backend, "budget_s": args.budget_s, "build_s": round(elapsed(), 1),
        "prepare": {}, "results": [], "skipped": [], "memory_estimate": {},
    }
    print(f"device={dev_name} dtype={args.dtype} size={args.size} unet_params={n_params / 1e6:.1f}M torch={torch.__version__} "
          f"diffusers={diffusers.__version__} overrides={overrides} (built in {elapsed():.0f} s)")
    reference = load_view(picture(0), elevation=30.0)
    queries = [load_view(picture(i + 1)) for i in range(args.queries)]

    # -- presets: compose, prepare the reference once (every saving off) -----------------------------
    setups: dict[str, dict] = {}
    for preset in args.presets:
        try:
            cfg = compose(preset, ["backbone=tiny_random", "progress=false", *overrides])
            score, search = instantiate_node(cfg, "score", Score), instantiate_node(cfg, "search", SearchStrategy)
        except Exception as e:  # e.g. a preset another change has not landed yet
            print(f"note: preset {preset!r} does not compose ({type(e).__name__}: {e}); skipped")
            report["skipped"].append({"preset": preset, "config": None, "reason": f"does not compose: {e}"})
            continue
        setups[preset] = {"score": score, "search": search, "est": Gen2SM(bb, score, search, progress=False)}

    def prepare(preset: str) -> bool:
        s = setups[preset]
        if "state" in s:
            return True
        if elapsed() > args.budget_s:
            report["skipped"].append({"preset": preset, "config": "prepare", "reason": "budget"})
            return False
        bb.configure(**OFF)
        sync()
        t = time.perf_counter()
        s["state"] = s["est"].prepare_reference(reference)
        sync()
        report["prepare"][preset] = round(time.perf_counter() - t, 2)
        print(f"{preset}: prepared the reference (N={s['score'].generator.n_views}) in {report['prepare'][preset]:.1f} s", flush=True)
        return True

    def chunk_call(rows: int, grad: bool) -> tuple[torch.Tensor, list[torch.Tensor]]:
        """One predict_noise call of ``rows`` distinct rows (with ``grad``: and the camera gradients)."""
        g = torch.Generator().manual_seed(0)
        shape = bb.capabilities.latent_shape
        cond = Condition({"clip": torch.randn(rows, 1, 768, generator=g), "concat": torch.randn(rows, *shape, generator=g)})
        cond = Condition({k: v.to(device=bb.device, dtype=bb.dtype) for k, v in cond.tensors.items()})
        x = torch.randn(rows, *shape, generator=g).to(bb.device)
        t = torch.full((rows,), 400, dtype=torch.int64, device=bb.device)
        d = [(0.3 * torch.randn(rows, generator=g)).to(bb.device).requires_grad_(grad) for _ in range(3)]
        with torch.set_grad_enabled(grad):
            out = bb.predict_noise(x, t, cond, *d)
            grads = list(torch.autograd.grad(out.pow(2).mean(), d[:2])) if grad else []
        return out.detach(), grads

    def warm_chunks(preset: str) -> None:
        """One no-grad call of chunk_rows rows and one gradient call of grad_chunk_rows rows."""
        score = setups[preset]["score"]
        chunk_call(getattr(score, "chunk_rows", 64), False)
        chunk_call(getattr(score, "grad_chunk_rows", 16), True)

    def compile_grad_check(preset: str, opts: dict) -> dict:
        """Compiled against eager output and camera gradients on one grad_chunk_rows call (compiles that shape)."""
        rows = getattr(setups[preset]["score"], "grad_chunk_rows", 16)
        bb.configure(**{**OFF, **backbone_options(opts), "compile": False})
        ref, gref = chunk_call(rows, True)
        bb.configure(compile={**compile_opts, "grad": True})
        t = time.perf_counter()
        out, g = chunk_call(rows, True)
        sync()

        def rel(a: torch.Tensor, b: torch.Tensor) -> float:
            return float((a.double() - b.double()).abs().max() / b.double().abs().max().clamp_min(1e-30))

        check = {"preset": preset, "rows": rows, "compile_s": round(time.perf_counter() - t, 1), "output_rel_err": rel(out, ref),
                 "grad_d_elevation_rel_err": rel(g[0], gref[0]), "grad_d_azimuth_rel_err": rel(g[1], gref[1])}
        print(f"compiled gradient check ({args.compile_mode}): {json.dumps(check)}", flush=True)
        return check

    def run(preset: str, name: str, opts: dict) -> None:
        s = setups[preset]
        compiled = name in COMPILED
        base = next((r for r in report["results"] if r["preset"] == preset and r["config"] == "base"), None)
        expected = (base["s_per_query"] * (args.queries + 1) if base else 0.0) + (args.compile_estimate_s if compiled else 0.0)
        if compiled and args.check_compile_grad and "compile_grad_check" not in report:
            expected += args.compile_estimate_s
        if elapsed() + expected > args.budget_s:
            note = f"skipped {preset}/{name}: expected {expected:.0f} s, {args.budget_s - elapsed():.0f} s of the budget left"
            print(note, flush=True)
            report["skipped"].append({"preset": preset, "config": name, "reason": note})
            return
        if not prepare(preset):
            return
        full = {**OFF, **opts}
        if hasattr(s["score"], "pack_blocks"):
            s["score"].pack_blocks = bool(full.pop("pack_blocks", False))
        else:
            full.pop("pack_blocks", None)
        if compiled:
            if args.check_compile_grad and "compile_grad_check" not in report:
                report["compile_grad_check"] = compile_grad_check(preset, opts)
            full["compile"] = {**compile_opts, "grad": args.compile_grad}
        bb.configure(**backbone_options(full))
        sync()
        t = time.perf_counter()
        if compiled:
            s["est"].estimate(s["state"], queries[0])  # compiles every shape
        elif cuda:  # kernels and their autotuning; nothing to warm on a CPU
            warm_chunks(preset)
        sync()
        warm = time.perf_counter() - t
        if cuda:
            torch.cuda.reset_peak_memory_stats()
        t = time.perf_counter()
        rows = 0
        for q in queries:
            rows += s["est"].estimate(s["state"], q).rows
        sync()
        per_query = (time.perf_counter() - t) / len(queries)
        peak = torch.cuda.max_memory_allocated() / 2**30 if cuda else float("nan")
        res = {"preset": preset, "config": name, "savings": {**bb.savings(), "pack_blocks": getattr(s["score"], "pack_blocks", False)},
               "options": {k: v for k, v in full.items()},
               "n_views": s["score"].generator.n_views, "n_samples": s["score"].n_samples,
               "chunk_rows": getattr(s["score"], "chunk_rows", None), "grad_chunk_rows": getattr(s["score"], "grad_chunk_rows", None),
               "warmup_s": round(warm, 2), "s_per_query": round(per_query, 3), "rows_per_query": rows / len(queries),
               "rows_per_s": round(rows / len(queries) / per_query, 1), "peak_gib": None if math.isnan(peak) else round(peak, 3)}
        base_s = base["s_per_query"] if base else per_query
        res["speedup_vs_base"] = round(base_s / per_query, 3)
        report["results"].append(res)
        print(f"{preset:>6} {name:>13} {res['n_views']:>4} {res['n_samples']:>3} {warm:8.1f} {per_query:9.2f} {res['speedup_vs_base']:8.3f} "
              f"{res['rows_per_query']:11.0f} {res['rows_per_s']:9.0f} {peak:9.2f}", flush=True)

    print(f"{'preset':>6} {'config':>13} {'N':>4} {'M':>3} {'warmup_s':>8} {'s/query':>9} {'speedup':>8} {'rows/query':>11} "
          f"{'rows/s':>9} {'peak_GiB':>9}")
    for phase, order in ((EAGER, list(setups)), (COMPILED, list(setups)[::-1])):  # compiled: the cheapest preset first
        for preset in order:
            for name, opts in phase.items():
                if name in configs:
                    run(preset, name, opts)

    # -- the memory estimate of gen2sm.backbones.memory next to the measured peaks -------------------
    if elapsed() < args.budget_s:
        bb.configure(**OFF)
        for grad in (False, True):
            m = row_memory(bb, grad)
            report["memory_estimate"]["grad" if grad else "no_grad"] = {
                "weight_GB": m.weight_bytes / GB, "fixed_GB": m.fixed_bytes / GB, "per_row_GB": m.per_row_bytes / GB,
                "saved_per_row_GB": None if m.saved_per_row_bytes is None else m.saved_per_row_bytes / GB, "method": m.method,
                "rows_at_24GB": m.rows_within(24 * GB), "rows_at_80GB": m.rows_within(80 * GB),
            }
        print("memory estimate (gen2sm.backbones.memory):", json.dumps(report["memory_estimate"]))
    report["total_s"] = round(elapsed(), 1)
    os.makedirs(os.path.dirname(os.path.abspath(args.out)), exist_ok=True)
    with open(args.out, "w") as f:
        json.dump(report, f, indent=1)
    print(f"wrote {args.out} ({len(report['results'])} configurations, {len(report['skipped'])} skipped, {report['total_s']:.0f} s)")
    return report


if __name__ == "__main__":
    main()
