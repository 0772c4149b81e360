"""Why one pair failed: the loss at the truth and at the estimate, per coarse roll, and along azimuth.

For pair ``--pair`` of the same pair set as ``benchmarks/oracle_accuracy.py`` (the same ``--objects``,
``--queries``, ``--seed`` and ranges) with the oracle backbone, it prints

1. the estimate (elevation, azimuth relative to the reference, query roll) and the search-stage loss
   there, and the loss at the truth: the looked-at viewpoint of the query turned upright
   (``View.rolled(-roll)``) relative to the looked-at reference — lower at the truth than at the
   estimate means the search missed it, higher means the loss itself is wrong there;
2. with ``--coarse``: for every coarse roll of the roll search (``roll=grid``), the viewpoint search's
   coarse stage alone — its best viewpoint, loss and other basins — and the loss at the truth's
   viewpoint at that roll (does the grid see the true basin?);
3. with ``--scan-roll RHO``: the loss along azimuth every ``--scan-step`` degrees at
   ``--scan-elevations`` (default: the truth's), the query de-rolled by ``RHO``;
4. with ``--line EL,AZ,RHO EL,AZ,RHO``: the loss at ``--line-points`` points on the straight line
   through two (elevation, azimuth, de-roll) points, from half its length before the first to half
   after the second (``truth`` for either is the truth): the roll–azimuth valley near a pole;
5. with ``--joint-from EL,AZ,RHO ...``: the roll search's joint CMA-ES (``roll=grid``'s settings,
   its extra generations included) from each of these starts, and where it ends.

Example (the 83.8° miss of ``benchmarks/results/roll/``)::

    python benchmarks/loss_probe.py --seed 32 --pair 0 --coarse --scan-roll -30 \\
        --objects pybullet:random_urdfs/641/641.obj pybullet:random_urdfs/642/642.obj \\
        pybullet:random_urdfs/643/643.obj procedural:770003 \\
        -- n_views=16 backbone.latent_scale=0.1 score=one_side roll=grid search.strategies.grid.schedule=sphere
"""

from __future__ import annotations

import argparse
import os
import sys

import numpy as np
import torch

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))  # the benchmarks' own _pair_set
os.environ.setdefault("PYOPENGL_PLATFORM", "egl")

from gen2sm import Gen2SM, load_view  # noqa: E402
from gen2sm.search.base import Candidate, SearchStrategy  # noqa: E402
from _pair_set import add_pair_set_arguments, pair_set  # noqa: E402


def main(argv: list[str] | None = None) -> dict:
    argv = sys.argv[1:] if argv is None else argv
    overrides: list[str] = []
    if "--" in argv:
        i = argv.index("--")
        argv, overrides = argv[:i], argv[i + 1:]
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--preset", default="light")
    add_pair_set_arguments(p)
    p.add_argument("--pair", type=int, required=True, help="index of the pair in the set (0-based, the table's order)")
    p.add_argument("--coarse", action="store_true", help="the coarse stage at every coarse roll")
    p.add_argument("--scan-roll", type=float, default=None, help="scan the loss along azimuth with the query de-rolled by this")
    p.add_argument("--scan-elevations", type=float, nargs="+", default=None)
    p.add_argument("--scan-step", type=float, default=7.5)
    p.add_argument("--line", nargs=2, default=None, metavar="EL,AZ,RHO", help="scan the loss along the line through two points")
    p.add_argument("--line-points", type=int, default=17)
    p.add_argument("--joint-from", nargs="+", default=None, metavar="EL,AZ,RHO", help="run the joint CMA-ES from these starts")
    p.add_argument("--threads", type=int, default=2)
    args = p.parse_args(argv)
    line = None if args.line is None else [a if a == "truth" else _triple(p, a, "--line") for a in args.line]
    starts = [_triple(p, spec, "--joint-from") for spec in args.joint_from or []]
    torch.set_num_threads(args.threads)
    pairs = pair_set(args)
    if not 0 <= args.pair < len(pairs):
        p.error(f"--pair must be in [0, {len(pairs)}): the set has {len(pairs)} pairs")
    pair = pairs[args.pair]
    est = Gen2SM.from_config(args.preset, ["backbone=oracle", f"backbone.mesh={pair.object}", "progress=false", *overrides])
    for flag, wanted in (("--coarse", args.coarse), ("--joint-from", starts)):
        if wanted and est.roll is None:  # before the estimate, which is the slow part
            p.error(f"{flag} needs roll=grid among the overrides")
    renderer = est.backbone.renderer
    reference = load_view(renderer.render(*pair.reference))
    reference = reference.with_elevation(reference.meta["looked_at_viewpoint"]["elevation"])
    state = est.prepare_reference(reference)
    query = load_view(renderer.render(*pair.query, roll=pair.query_roll))
    pose = est.estimate(state, query)
    upright = query.rolled(-pair.query_roll).meta["looked_at_viewpoint"]
    truth = (float(upright["elevation"]), (float(upright["azimuth"]) - float(reference.meta["looked_at_viewpoint"]["azimuth"])) % 360.0)
    t = lambda v: torch.tensor([float(v)], dtype=torch.float64)  # noqa: E731

    def rolled_objective(rho: float):
        return est.score.objective(est.backbone, state, query.rolled(rho))

    def objective(rho: float):
        return SearchStrategy.stage_of(rolled_objective(rho), "search")

    def value(f, el: float, az: float) -> float:
        """The loss of ``f`` at one viewpoint."""
        with torch.no_grad():
            return float(torch.as_tensor(f(t(el), t(az))).reshape(-1)[0])

    def loss(rho: float, el: float, az: float) -> float:
        return value(objective(rho), el, az)

    out: dict = {"pair": args.pair, "object": pair.object, "query": list(pair.query), "query_roll": pair.query_roll}
    out["estimate"] = {"elevation": pose.elevation, "azimuth": pose.azimuth, "roll": pose.roll,
                       "loss": loss(-pose.roll, pose.elevation, pose.azimuth)}
    out["truth"] = {"elevation": truth[0], "azimuth": truth[1], "roll": pair.query_roll, "loss": loss(-pair.query_roll, *truth)}
    print(f"pair {args.pair}: {pair.object}, query {tuple(round(v, 1) for v in pair.query)}, roll {pair.query_roll:.1f}")
    for k in ("estimate", "truth"):
        e = out[k]
        print(f"  {k:<8} elevation {e['elevation']:7.2f}  azimuth {e['azimuth']:7.2f}  roll {e['roll']:7.2f}  loss {e['loss']:.4g}")
    if args.coarse:
        coarse = est.search.strategies[0] if hasattr(est.search, "strategies") else est.search
        out["coarse"] = []
        print("  coarse stage per coarse de-roll:")
        for rho in est.roll.coarse_rolls:
            f = objective(rho)
            r = coarse.run(f, Candidate(None), est.bounds)
            at_truth = value(f, *truth)
            out["coarse"].append({"deroll": rho, "elevation": r.elevation, "azimuth": r.azimuth, "loss": r.loss,
                                  "alternatives": [list(a) for a in r.alternatives], "loss_at_truth_viewpoint": at_truth})
            print(f"    de-roll {rho:+6.1f}: best ({r.elevation:6.1f}, {r.azimuth:6.1f}) loss {r.loss:.3g}; other basins "
                  f"{[(round(e, 1), round(a, 1)) for e, a in r.alternatives]}; at the truth's viewpoint {at_truth:.3g}")
    if args.scan_roll is not None:
        f = objective(args.scan_roll)
        azimuths = np.arange(0.0, 360.0, args.scan_step)
        out["scan"] = {}
        print(f"  loss along azimuth, de-roll {args.scan_roll:+.1f}:")
        for el in args.scan_elevations or [truth[0]]:
            with torch.no_grad():
                v = f(torch.full((len(azimuths),), float(el), dtype=torch.float64), torch.tensor(azimuths, dtype=torch.float64))
            v = torch.as_tensor(v).double().numpy()
            out["scan"][float(el)] = [[float(a), float(x)] for a, x in zip(azimuths, v)]
            print(f"    elevation {el:6.1f}: " + " ".join(f"{a:g}:{x:.2g}" for a, x in zip(azimuths, v)))
    if line is not None:
        truth3 = np.array([truth[0], truth[1], -pair.query_roll])
        ends = [truth3 if a == "truth" else np.array(a) for a in line]
        ends[1][1] = ends[0][1] + ((ends[1][1] - ends[0][1] + 180.0) % 360.0 - 180.0)  # the short way round
        out["line"] = []
        print("  loss along the line (elevation, azimuth, de-roll):")
        for s in np.linspace(-0.5, 1.5, args.line_points):
            e, a, rho = ends[0] + s * (ends[1] - ends[0])
            v = loss(float(rho), float(e), float(a) % 360.0)
            out["line"].append([float(s), float(e), float(a) % 360.0, float(rho), v])
            print(f"    {s:5.2f}: ({e:6.2f}, {a % 360.0:7.2f}, {rho:+7.2f}) loss {v:.3g}")
    if starts:
        from gen2sm.search.base import SearchResult

        out["joint"] = []
        print("  the joint CMA-ES from given starts (elevation, azimuth, de-roll):")
        for el, az, rho in starts:
            joint = est.roll._joint(rolled_objective, rho, SearchResult(el, az, float("inf"), [], 0, 0.0), est.bounds, [], False)
            est.roll._generations(joint, rolled_objective, est.roll.extra_iterations, est.bounds, [], False)
            v, e, a, r = joint.best
            out["joint"].append({"start": [el, az, rho], "end": [e, a, r], "loss": v})
            print(f"    from ({el:.1f}, {az:.1f}, {rho:+.1f}): ({e:.2f}, {a:.2f}, {r:+.2f}) loss {v:.3g}")
    return out


def _triple(p: argparse.ArgumentParser, spec: str, flag: str) -> tuple[float, float, float]:
    """Three comma-separated numbers, or the parser's error naming ``flag``."""
    try:
        a, b, c = (float(x) for x in spec.split(","))
    except ValueError:
        p.error(f"{flag} takes three comma-separated numbers, got {spec!r}")
    return a, b, c


if __name__ == "__main__":
    main()
