"""Rows against accuracy, side by side in one run: every preset and row saving on the same held-out pairs.

For each configuration (a preset plus overrides, :data:`CONFIGS`) and each pair it prints and saves
the rows per query (denoiser rows, deterministic), the seconds per query on this machine's CPU, the
accuracy at 15° and 30° and the median rotation error, beside the trivial baselines measured on the
same pairs: a random azimuth (at the true elevation, as the search knows it; its p-value against the
observed acc@30) and "no change" (the reference's own viewpoint). It draws ``frontier.png``: rows per
query (log) against acc@15 and the median error, one point per configuration, the Pareto front
joined.

Tracks:

* ``oracle`` — the degradation oracle (``backbone=oracle backbone.degradation=s``, a simulated
  generation error growing with the viewpoint change; ``s = 1`` by default, ``s = 0`` is the exact
  oracle) on procedural objects: ``procedural:720000+`` by default (held-out for the first presets,
  whose rungs were chosen on ``procedural:710000+``; today's ``fast`` and ``light`` were re-chosen
  after seeing these pairs, so they are now a tuning set) and ``--object-start 740000``, the fresh
  held-out set nothing was tuned on, with ``--seed 21`` (new objects and new viewpoints: seed 20's
  are the tuning set's), fixed before today's presets were run on it. ``paper`` is dear here, so
  ``--only-missed-by light fast`` runs it on the pairs those missed only: an upper bound on what
  they lose to it. One oracle per
  object is shared by every configuration, so renders are cached across them (seconds/query of the
  later configurations are then lower than alone; rows are not affected).
* ``shipped`` — the shipped small model (``backbone=shipped``, its declared timestep range) on
  held-out procedural objects (``procedural:100000+``, never trained on).

The pairs are :func:`gen2sm.data.pairs.synthetic_pairs` of ``--objects`` objects × ``--queries``
queries, fixed by ``--seed`` before any result; the search starts at the query's true elevation.
Each configuration's pairs go to ``--out/runs/<configuration>.json`` after every object, and
``results.json``/``table.md`` hold every configuration saved in ``--out`` (so runs of different
configurations may share it, one after another or at once); a rerun skips the objects already there
(resumable). Example (the README's figures)::

    python benchmarks/frontier.py --track oracle --objects 16 --queries 3 --out benchmarks/results/frontier/oracle_s1
    python benchmarks/frontier.py --track oracle --strength 0 --configs light fast --objects 8 --queries 3 \\
        --out benchmarks/results/frontier/oracle_s0
    python benchmarks/frontier.py --track oracle --configs light fast --objects 16 --queries 3 --object-start 740000 \\
        --seed 21 --out benchmarks/results/frontier/heldout_seed21_s1
    python benchmarks/frontier.py --track oracle --configs paper --only-missed-by light fast --objects 16 --queries 3 \\
        --object-start 740000 --seed 21 --out benchmarks/results/frontier/heldout_seed21_s1
    python benchmarks/frontier.py --track oracle --strength 0 --configs light fast --objects 8 --queries 3 --object-start 740000 \\
        --seed 21 --out benchmarks/results/frontier/heldout_seed21_s0
    python benchmarks/frontier.py --track shipped --configs light fast --objects 16 --queries 3 --out benchmarks/results/frontier/shipped
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import math
import os
import sys
import time
from pathlib import Path

import torch

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))

from gen2sm.config import model_timestep_range  # noqa: E402
from gen2sm.data.pairs import synthetic_pairs  # noqa: E402
from gen2sm.eval.synthetic import PairResult, run_pairs, viewpoint_change  # noqa: E402

#: the benchmarks' own config groups (``search=grid_fast``, ``search=halving``, ``search=halving_trust``), on the
#: search path of every configuration composed here (``extra_search_path``)
BENCHMARK_CONFIGS = Path(__file__).resolve().parent / "configs"

#: configuration name -> (preset, overrides): the presets, and each row saving alone on top of the
#: paper's 64 views at M = 1 (so every saving's cost and worth shows apart)
CONFIGS: dict[str, tuple[str, list[str]]] = {
    "paper": ("paper", []),
    "light": ("light", []),
    "fast": ("fast", []),
    "grid 6 views": ("fast", ["search=grid"]),
    "grid_fast 6 views": ("fast", ["search=grid_fast"]),
    "halving_trust 64 views": ("fast", ["n_views=64", "search=halving_trust"]),
    "grid M=1": ("paper", ["n_samples=1", "n_samples_refine=1", "search=grid"]),
    "halving 3-8 views": ("fast", ["n_views=64", "search=halving"]),
    "halving 1 basin": ("fast", ["n_views=64", "search=halving", "search.strategies.halving.basins=1"]),
    # the refinement's early stop (TrustRegionRefine(settle=...)): two tries in a row under 0.5 degrees end it
    "light settle 0.5": ("light", ["search.strategies.trust.settle=0.5"]),
    "fast settle 0.5": ("fast", ["search.strategies.trust.settle=0.5"]),
}
DEFAULT_CONFIGS = ("paper", "light", "fast", "halving 3-8 views", "halving 1 basin")


def _accuracy_module():
    spec = importlib.util.spec_from_file_location("gen2sm_bench_accuracy", Path(__file__).with_name("accuracy.py"))
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)  # type: ignore[union-attr]
    return mod


def track_overrides(track: str, strength: float, resolution: int, render_size: int) -> list[str]:
    """The backbone overrides of a track."""
    if track == "oracle":
        return ["backbone=oracle", f"backbone.degradation={strength:g}", f"backbone.resolution={resolution}",
                f"backbone.render_size={render_size}", "backbone.latent_scale=0.05"]
    if track == "shipped":
        lo, hi = model_timestep_range(None)  # the shipped weights' declared score timestep range
        return ["backbone=shipped", f"timestep_range=[{lo},{hi}]"]
    raise ValueError(f"unknown track {track!r}; known: oracle, shipped")


def track_objects(track: str, n: int, start: int | None) -> list[str]:
    """Held-out objects of a track (``start`` overrides the first seed)."""
    first = start if start is not None else (720000 if track == "oracle" else 100000)
    return [f"procedural:{first + i}" for i in range(n)]


def pareto(points: list[tuple[float, float]]) -> list[int]:
    """Indices of the points ``(cost, quality)`` no other point beats on both (lower cost, higher quality), by cost."""
    order = sorted(range(len(points)), key=lambda i: (points[i][0], -points[i][1]))
    front, best = [], -math.inf
    for i in order:
        if points[i][1] > best:
            front.append(i)
            best = points[i][1]
    return front


def _slug(name: str) -> str:
    return name.replace(" ", "_").replace("=", "")


def _pair_json(r: PairResult) -> dict:
    return {"object": r.pair.object, "reference": r.pair.reference, "query": r.pair.query, "estimate": [r.elevation, r.azimuth],
            "rotation_error": r.rotation_error, "viewpoint_change": viewpoint_change(r.pair), "rows": r.rows, "seconds": r.seconds}


def missed_pairs(runs: dict[str, list[PairResult]], configs: list[str], pairs: list, degrees: float) -> list:
    """The pairs (of ``pairs``, in their order) that any of ``configs`` missed by more than ``degrees`` in ``runs``.

    Raises:
        SystemExit: a configuration has no saved pairs (run it first).
    """
    bad = set()
    for name in configs:
        if not runs.get(name):
            raise SystemExit(f"--only-missed-by {name!r}: no saved pairs of it in --out; run it there first")
        bad |= {id(r.pair) for r in runs[name] if not r.rotation_error <= degrees}
    return [q for q in pairs if id(q) in bad]


def save_run(out: Path, name: str, results: list[PairResult], meta: dict, shard: tuple[int, int] | None = None) -> None:
    """``out/runs/<name>[.<k>of<n>].json``: one configuration's pairs (of one shard of the objects), so runs of
    different configurations or shards can share ``out``."""
    (out / "runs").mkdir(parents=True, exist_ok=True)
    path = _run_path(out, name, shard)
    tmp = path.with_suffix(".tmp")
    tmp.write_text(json.dumps({"name": name, "meta": meta, "pairs": [_pair_json(r) for r in results]}, indent=1))
    tmp.replace(path)


def _run_path(out: Path, name: str, shard: tuple[int, int] | None) -> Path:
    return out / "runs" / (f"{_slug(name)}.json" if shard is None else f"{_slug(name)}.{shard[0]}of{shard[1]}.json")


def load_runs(out: Path, pairs: list, only: Path | None = None) -> dict[str, list[PairResult]]:
    """Every configuration saved in ``out/runs`` (its shards joined), as results on ``pairs`` in their order (matched by
    object, reference and query)."""
    index = {(q.object, tuple(q.reference), tuple(q.query)): q for q in pairs}
    objects = {q.object for q in pairs}
    position = {id(q): i for i, q in enumerate(pairs)}
    runs: dict[str, list[PairResult]] = {}
    paths = ([only] if only.exists() else []) if only is not None else sorted((out / "runs").glob("*.json")) if (out / "runs").exists() else []
    for path in paths:
        data = json.loads(path.read_text())
        results = []
        for d in data["pairs"]:
            q = index.get((d["object"], tuple(d["reference"]), tuple(d["query"])))
            if q is None:
                if d["object"] in objects:
                    raise ValueError(f"{path} holds a pair of {d['object']} that is not one of this run's pairs (another --seed or "
                                     f"--queries?); use another --out")
                continue  # an object beyond this run's --objects (the pairs of fewer objects are a prefix of the same list)
            results.append(PairResult(pair=q, elevation=d["estimate"][0], azimuth=d["estimate"][1], rotation_error=d["rotation_error"],
                                      elevation_error=d["estimate"][0] - q.query[0], azimuth_error=float("nan"), rows=d["rows"],
                                      seconds=d["seconds"]))
        runs.setdefault(data["name"], []).extend(results)
    for name, results in runs.items():
        seen = {id(r.pair) for r in results}
        if len(seen) != len(results):
            raise ValueError(f"{out / 'runs'} holds a pair of {name!r} twice (two runs of one shard?); remove the stale file")
        results.sort(key=lambda r: position[id(r.pair)])
    return runs


def write(out: Path, runs: dict[str, list[PairResult]], meta: dict, summary) -> str:
    """Write ``results.json`` (every configuration's summary and pairs) and ``table.md``; return the table."""
    out.mkdir(parents=True, exist_ok=True)
    order = [n for n in CONFIGS if n in runs] + [n for n in runs if n not in CONFIGS]
    runs = {n: runs[n] for n in order if runs[n]}
    data: dict = {"meta": meta, "runs": {}}
    paper_rows = summary(runs["paper"])["rows_per_query"] if "paper" in runs else None
    lines = ["| configuration | pairs | rows/query | rows vs paper | s/query (CPU) | acc@15 | acc@30 | median | p (acc@30 vs random) |",
             "|---|---|---|---|---|---|---|---|---|"]
    base = None
    for name, results in runs.items():
        s = summary(results)
        base = base or s
        data["runs"][name] = {"summary": s, "pairs": [_pair_json(r) for r in results]}
        ratio = f"{100 * s['rows_per_query'] / paper_rows:.1f}%" if paper_rows else "—"
        lines.append(f"| {name} | {s['pairs']} | {s['rows_per_query']:.0f} | {ratio} | {s['seconds_per_query']:.1f} | "
                     f"{100 * s['acc15']:.0f}% | {100 * s['acc30']:.0f}% | {s['median']:.1f}° | {s['p_value']:.2g} |")
    if base is not None:
        lines.append(f"| random azimuth | {base['pairs']} | 0 | — | — | — | {100 * base['chance_acc30']:.0f}% | — | — |")
        lines.append(f"| no change | {base['pairs']} | 0 | — | — | — | {100 * base['no_change_acc30']:.0f}% | "
                     f"{base['no_change_median']:.1f}° | — |")
    table = "\n".join(lines) + "\n"
    (out / "results.json").write_text(json.dumps(data, indent=1))
    (out / "table.md").write_text(table)
    return table


def plot(out: Path, runs: dict[str, list[PairResult]], summary, title: str) -> Path:
    """``frontier.png``: rows/query (log) against acc@15 and against the median error, Pareto front joined."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import matplotlib.ticker

    names = [n for n, r in runs.items() if r]
    stats = [summary(runs[n]) for n in names]
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.8))
    for ax, (metric, label, sign) in zip(axes, (("acc15", "acc@15 (%)", 1.0), ("median", "median error (°)", -1.0))):
        xs = [s["rows_per_query"] for s in stats]
        ys = [100 * s[metric] if metric == "acc15" else s[metric] for s in stats]
        ax.scatter(xs, ys, c=["tab:red" if n in ("paper", "light", "fast") else "tab:blue" for n in names], zorder=3)
        placed: list[tuple[float, float]] = []
        span = (max(ys) - min(ys)) or 1.0
        for x, y, n in sorted(zip(xs, ys, names)):
            # a label near an earlier one (within 15% in rows and 4% of the range) goes below its point
            near = sum(abs(math.log(x / px)) < 0.15 and abs(y - py) < 0.04 * span for px, py in placed)
            ax.annotate(n, (x, y), textcoords="offset points", xytext=(4, 4 - 11 * near), fontsize=8)
            placed.append((x, y))
        front = pareto([(x, sign * y) for x, y in zip(xs, ys)])
        ax.plot([xs[i] for i in front], [ys[i] for i in front], "k--", lw=0.8, zorder=2, label="Pareto front")
        if metric == "acc15" and stats:
            ax.axhline(100 * stats[0]["chance_acc30"], color="grey", lw=0.8, ls=":", label="random azimuth (acc@30)")
        ax.set_xscale("log")
        ax.xaxis.set_minor_formatter(matplotlib.ticker.NullFormatter())  # the minor ticks' labels overlap
        ax.set_xlabel("denoiser rows per query")
        ax.set_ylabel(label)
        ax.legend(fontsize=7)
    fig.suptitle(title, fontsize=9)
    fig.tight_layout()
    fig.savefig(out / "frontier.png", dpi=100)
    plt.close(fig)
    return out / "frontier.png"


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--track", default="oracle", choices=["oracle", "shipped"])
    p.add_argument("--configs", nargs="+", default=list(DEFAULT_CONFIGS), choices=list(CONFIGS))
    p.add_argument("--objects", type=int, default=16)
    p.add_argument("--queries", type=int, default=3)
    p.add_argument("--object-start", type=int, default=None, help="first procedural seed (default: the track's held-out range)")
    p.add_argument("--strength", type=float, default=1.0, help="the oracle's degradation s")
    p.add_argument("--resolution", type=int, default=16, help="the oracle's pixel-latent side")
    p.add_argument("--render-size", type=int, default=64, help="side of the oracle's (and the queries') renders")
    p.add_argument("--seed", type=int, default=20, help="the pairs' seed")
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--shard", default=None, metavar="K/N",
                   help="run only the objects K, K+N, K+2N, ... (0-based) of the list, e.g. two processes with 0/2 and 1/2 into one --out")
    p.add_argument("--out", default="benchmarks/results/frontier/oracle_s1")
    p.add_argument("--report-only", action="store_true",
                   help="compute nothing: write the table and the plot of what --out holds for these --configs on these "
                        "--objects' pairs, into --out/report_<objects>x<queries>/")
    p.add_argument("--only-missed-by", nargs="+", default=None, metavar="CONFIG", choices=list(CONFIGS),
                   help="run --configs only on the pairs these configurations (saved in --out) miss by more than "
                        "--miss-degrees, saved as '<configuration> on <CONFIG> misses': what bounds the accuracy those "
                        "configurations lose to --configs without running --configs on every pair")
    p.add_argument("--miss-degrees", type=float, default=15.0, help="a miss of --only-missed-by: a rotation error above this")
    p.add_argument("overrides", nargs="*", help="extra config overrides for every configuration")
    args = p.parse_args(argv)
    torch.set_num_threads(args.threads)
    from gen2sm.estimator import Gen2SM

    acc = _accuracy_module()
    objects = track_objects(args.track, args.objects, args.object_start)
    pairs = synthetic_pairs(objects, args.queries, seed=args.seed)
    meta = {"args": vars(args), "configs": {n: CONFIGS[n] for n in args.configs}, "started": time.strftime("%Y-%m-%d %H:%M:%S"),
            "torch": torch.__version__, "threads": torch.get_num_threads()}
    out = Path(args.out)
    done = load_runs(out, pairs)
    runs: dict[str, list[PairResult]] = {n: [] for n in args.configs}
    common = ["progress=false", *track_overrides(args.track, args.strength, args.resolution, args.render_size), *args.overrides]
    shard = None
    if args.shard is not None:
        k, n = (int(v) for v in args.shard.split("/"))
        if not 0 <= k < n:
            raise SystemExit(f"--shard must be K/N with 0 <= K < N, got {args.shard}")
        shard = (k, n)
    mine = [] if args.report_only else objects if shard is None else objects[shard[0]::shard[1]]
    missed = None
    if args.only_missed_by:
        missed = missed_pairs(done, args.only_missed_by, pairs, args.miss_degrees)
        mine = [o for o in mine if any(q.object == o for q in missed)]
    for obj in mine:
        group = [q for q in pairs if q.object == obj and (missed is None or any(q is m for m in missed))]
        backbone = None
        for config in args.configs:
            preset, ov = CONFIGS[config]
            name = config if missed is None else f"{config} on {'+'.join(args.only_missed_by)} misses"
            runs.setdefault(name, [])
            if len([r for r in done.get(name, []) if r.pair.object == obj]) == len(group):  # done before: resumed
                # what this process's own file holds is saved again with what it adds
                runs[name] += [r for r in load_runs(out, pairs, _run_path(out, name, shard)).get(name, []) if r.pair.object == obj]
                continue

            def estimator(o: str, preset=preset, ov=ov) -> Gen2SM:
                nonlocal backbone
                overrides = [*common, *ov, *([f"backbone.mesh={o}"] if args.track == "oracle" else [])]
                est = Gen2SM.from_config(preset, overrides, extra_search_path=[BENCHMARK_CONFIGS], backbone=backbone)
                backbone = est.backbone
                return est

            t0 = time.time()
            results = run_pairs(group, estimator, known_query_elevation=True)
            runs[name] += results
            save_run(out, name, runs[name], meta, shard)
            errs = " ".join(f"{r.rotation_error:.1f}" for r in results)
            print(f"{obj:>18} {name:>16}: errors {errs}  rows/q {sum(r.rows for r in results) / len(results):.0f}  "
                  f"{time.time() - t0:.0f} s", flush=True)
        write(out, load_runs(out, pairs), meta, acc.summary)
    runs = load_runs(out, pairs)
    if args.report_only:  # a report of a prefix of the objects: its own folder, the saved runs untouched
        runs = {n: r for n, r in runs.items() if n in args.configs or n.split(" on ")[0] in args.configs}
        out = out / f"report_{args.objects}x{args.queries}"
    table = write(out, runs, meta, acc.summary)
    print(table)
    title = (f"{args.track} track" + (f", s = {args.strength:g}" if args.track == "oracle" else "") +
             f": {len(pairs)} pairs ({args.objects} objects from {objects[0]}, {args.queries} queries each, seed {args.seed})")
    print(f"plot: {plot(out, runs, acc.summary, title)}")


if __name__ == "__main__":
    main()
