r"""``gen2sm demo``: the whole pipeline with the shipped small model on a shipped example pair.

The example pair (``gen2sm/assets/demo/reference.png`` and ``query.png``) are 128-px renders of a
**held-out object** (never trained on) from two viewpoints 84° apart (:data:`DEMO_PAIR`, picked by a
seeded rule that looks at no model's result; :func:`held_out_demo_pair`). The PNGs carry their
true camera poses (``gen2sm.data.synthetic.save_render``), so the demo knows the answer. It runs the
``demo`` preset (the shipped model, ``backbone=shipped``, two-side score with 8 intermediate views,
the official grid) on the CPU — the search starts at the query's elevation from its metadata, as the
official code starts from an elevation estimate — prints the estimate and its rotation error next to
those of two model-free guesses (:func:`trivial_baselines`: "no change", and a random azimuth), and
writes ``demo.png`` (reference, query, the intermediate views generated from the reference, the same
views generated from the query at the estimated pose, and the score over azimuth) and
``result.json`` to the output folder.
"""

from __future__ import annotations

import json
import os
import time
from pathlib import Path
from typing import Any

import torch

__all__ = ["run_demo", "trivial_baselines", "figure_summary", "DEMO_THRESHOLD", "ROW_TITLES", "DEMO_PAIR", "HELD_OUT_DEMO_PAIR", "held_out_demo_pair", "demo_assets", "render_demo_assets"]

#: the demo pair, **pre-registered**: the rule of :func:`held_out_demo_pair` (seed 0) picks it without
#: looking at any model's result: a held-out object (``procedural:300000+``, never rendered by
#: training, its diagnosis or the benchmark tracks) and a viewpoint change in [60°, 90°]. It is never
#: swapped for a pair that happens to work.
HELD_OUT_DEMO_PAIR: dict[str, Any] = {
    "object": "procedural:300001",
    "reference": (39.475606623645966, 0.9858600612533142, 1.8),
    "query": (2.0151345183278613, 78.15224495413456, 1.8),
    "render_size": 128,
    "viewpoint_change": 84.48516227133184,
    "rule": "held_out_demo_pair(seed=0)",
}

#: the shipped example: object, reference and query camera viewpoints (elevation°, azimuth°, radius)
DEMO_PAIR: dict[str, Any] = {**HELD_OUT_DEMO_PAIR, "track": "a held-out object (never trained on), 84° apart"}


def held_out_demo_pair(seed: int = 0, objects: int = 8, change: tuple[float, float] = (60.0, 90.0)) -> dict[str, Any]:
    """The pre-registered demo pair: the first seeded pair of held-out objects with a viewpoint change in ``change``.

    Pairs are :func:`gen2sm.data.pairs.synthetic_pairs` of ``procedural:300000`` … ``300000 + objects - 1``
    (4 queries each, ``seed``), in order; the viewpoint change is the angle of the true relative
    rotation (:func:`gen2sm.eval.synthetic.viewpoint_change`).

    Raises:
        ValueError: no pair has a viewpoint change in the range.
    """
    from gen2sm.data.pairs import synthetic_pairs
    from gen2sm.eval.synthetic import viewpoint_change

    for p in synthetic_pairs([f"procedural:{300000 + i}" for i in range(objects)], 4, seed=seed):
        delta = viewpoint_change(p)
        if change[0] <= delta <= change[1]:
            return {"object": p.object, "reference": p.reference, "query": p.query, "render_size": 128,
                    "viewpoint_change": delta, "rule": f"held_out_demo_pair(seed={seed})"}
    raise ValueError(f"no pair of {objects} held-out objects has a viewpoint change in {change}; use more objects")


def demo_assets() -> Path:
    """Folder of the shipped example pair."""
    return Path(__file__).resolve().parent / "assets" / "demo"


def render_demo_assets(folder: str | os.PathLike | None = None) -> Path:
    """Render the example pair of :data:`DEMO_PAIR` into ``folder`` (default: the shipped one)."""
    from gen2sm.data.synthetic import Renderer, load_mesh, save_render

    out = demo_assets() if folder is None else Path(folder)
    out.mkdir(parents=True, exist_ok=True)
    with Renderer(load_mesh(DEMO_PAIR["object"]), size=DEMO_PAIR["render_size"]) as r:
        save_render(r.render(*DEMO_PAIR["reference"]), out / "reference.png")
        save_render(r.render(*DEMO_PAIR["query"]), out / "query.png")
    return out


def _truth(reference: Any, query: Any) -> torch.Tensor:
    """Ground-truth reference → query camera rotation from the poses in the PNG metadata."""
    Rr = torch.tensor(reference.meta["pose"], dtype=torch.float64)[:3, :3]
    Rq = torch.tensor(query.meta["pose"], dtype=torch.float64)[:3, :3]
    return Rq @ Rr.T


def trivial_baselines(
    reference_elevation: float, query_elevation: float, reference_rect: torch.Tensor, query_rect: torch.Tensor,
    truth: torch.Tensor, n_azimuths: int = 720, upright: str = "looked_at",
) -> dict[str, Any]:
    """The errors a model-free guess gets on the pair: "no change" and a random azimuth.

    * ``no_change`` — the query is guessed at the reference's own viewpoint (azimuth 0, the
      reference's elevation): the rotation error of that guess, degrees;
    * ``random_azimuth`` — the query's true elevation with a uniformly random azimuth: the median
      rotation error and the probability of landing within 15° and 30° (``n_azimuths`` even steps).

    ``upright`` reads the guessed viewpoints into rotations as the estimator does
    (:func:`gen2sm.geometry.camera_rotation`).
    """
    from gen2sm import geometry
    from gen2sm.eval.metrics import random_azimuth_errors

    still = geometry.relative_rotation(reference_elevation, reference_elevation, 0.0, reference_rect, query_rect, upright=upright)
    err = random_azimuth_errors(reference_elevation, query_elevation, truth, n_azimuths, reference_rect, query_rect, upright)
    return {
        "no_change": float(geometry.rotation_error(still, truth)),
        "random_azimuth": {"median": float(err.median()), "acc15": float((err < 15.0).double().mean()),
                           "acc30": float((err < 30.0).double().mean())},
    }


def run_demo(out: str | os.PathLike = "gen2sm_demo", progress: bool = True, overrides: list[str] | None = None,
             unknown_elevations: bool = False) -> dict:
    """Run the demo (module docstring); returns the result dict also written to ``out/result.json``.

    With ``unknown_elevations`` nobody knows an elevation: both come from ``elevation=one2345``
    (with the shipped model's own generations), and the result records them.
    """
    from gen2sm import geometry
    from gen2sm.estimator import Gen2SM
    from gen2sm.images import load_view

    start = time.perf_counter()
    torch.manual_seed(0)
    assets = demo_assets()
    if not (assets / "reference.png").is_file():
        raise ValueError(f"the demo images are missing from {assets}; reinstall gen2sm")
    reference = load_view(assets / "reference.png")
    query = load_view(assets / "query.png")
    if unknown_elevations:
        est = Gen2SM.from_config("demo", [f"progress={bool(progress)}", "elevation=one2345", *(overrides or [])])
        state = est.prepare_reference(reference)  # the elevation estimated
    else:
        query = query.with_elevation(query.meta["looked_at_viewpoint"]["elevation"])  # the grid's starting elevation
        ref_el = reference.meta["looked_at_viewpoint"]["elevation"]
        est = Gen2SM.from_config("demo", [f"progress={bool(progress)}", *(overrides or [])])
        state = est.prepare_reference(reference, elevation=ref_el)
    pose = est.estimate(state, query)
    truth = _truth(reference, query)
    error = float(geometry.rotation_error(pose.rotation, truth))
    q_true = query.meta["looked_at_viewpoint"]
    true_az = float((q_true["azimuth"] - reference.meta["looked_at_viewpoint"]["azimuth"]) % 360.0)
    estimate_seconds = time.perf_counter() - start
    baselines = trivial_baselines(state.elevation, float(q_true["elevation"]), reference.rect, query.rect, truth, upright=est.upright)
    result = {
        "reference": "reference.png", "query": "query.png", "pair": {k: list(v) if isinstance(v, tuple) else v for k, v in DEMO_PAIR.items()},
        "estimate": {"elevation": pose.elevation, "azimuth": pose.azimuth},
        "truth": {"elevation": float(q_true["elevation"]), "azimuth": true_az},
        "rotation_error_deg": error, "rows": pose.rows, "seconds": round(estimate_seconds, 1),
        "baselines": baselines, "unknown_elevations": bool(unknown_elevations),
        "elevations": {"reference": {"used": state.elevation, "true": float(reference.meta["looked_at_viewpoint"]["elevation"]),
                                     "method": (state.info.get("elevation") or {}).get("method", "view")},
                       "query_start": pose.initial_elevation},
    }
    if unknown_elevations:
        print(f"elevations estimated (one2345): reference {state.elevation:.1f}° (true "
              f"{result['elevations']['reference']['true']:.1f}°), query start {pose.initial_elevation:.1f}°")
    print(f"query viewpoint estimate: elevation {pose.elevation:6.1f}°, azimuth {pose.azimuth:6.1f}° (relative to the reference)")
    print(f"truth:                    elevation {q_true['elevation']:6.1f}°, azimuth {true_az:6.1f}°")
    print(f"rotation error {error:.1f}° ({pose.rows} denoiser rows, {estimate_seconds:.0f} s)")
    rnd = baselines["random_azimuth"]
    print(f"baselines: 'no change' (the reference's own viewpoint) {baselines['no_change']:.1f}°; random azimuth at the true "
          f"elevation: median {rnd['median']:.1f}°, within 30° {100 * rnd['acc30']:.0f}% of the time")
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    figure = _figure(est, state, query, pose, true_az, out / "demo.png", error, baselines)
    result["figure"] = str(figure.name)
    (out / "result.json").write_text(json.dumps(result, indent=1))
    print(f"figure: {figure}  (total {time.perf_counter() - start:.0f} s)")
    return result


#: the rotation error under which the demo counts an estimate as found (the paper's coarser accuracy threshold)
DEMO_THRESHOLD = 30.0


def figure_summary(error: float, baselines: dict[str, Any], threshold: float = DEMO_THRESHOLD) -> list[str]:
    """The demo figure's two lines of text: the estimate's rotation error and whether it is within
    ``threshold`` degrees, then the model-free baselines on the same pair (:func:`trivial_baselines`).

    Example: ``figure_summary(37.9, {"no_change": 86.4, "random_azimuth": {"median": 90.0, "acc30": 0.17}})[0]``
    is ``"rotation error 37.9°: missed the 30° mark"``.
    """
    verdict = f"within {threshold:g}°" if error < threshold else f"missed the {threshold:g}° mark"
    rnd = baselines["random_azimuth"]
    return [
        f"rotation error {error:.1f}°: {verdict}",
        f"baselines on this pair: 'no change' (the reference's own viewpoint) {baselines['no_change']:.1f}°; "
        f"a random azimuth: median {rnd['median']:.1f}°, within {threshold:g}° {100 * rnd['acc30']:.0f}% of the time",
    ]


#: the titles of the figure's two rows of intermediate views
ROW_TITLES = (
    "intermediate views generated from the reference (elevation/azimuth): the views the query is scored against",
    "the same viewpoints generated from the query placed at the estimated pose: like the row above when the estimate is right",
)


def _figure(est: Any, state: Any, query: Any, pose: Any, true_az: float, path: Path, error: float,
            baselines: dict[str, Any]) -> Path:
    """Reference, query, the score over azimuth, the error against the baselines, and the intermediate
    views from both sides (:data:`ROW_TITLES`)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    from gen2sm.pixels import to_float

    backbone, score = est.backbone, est.score
    inter = state.views
    views = to_float(inter.images)
    v_el, v_az = inter.elevation, inter.azimuth
    n = len(inter)
    with torch.no_grad():  # the same intermediate viewpoints, generated from the query at the estimate
        q_cond = backbone.encode(query.image[None].to(backbone.device), [query.meta])
        from_query = backbone.generate_at(
            q_cond, pose.elevation, v_el, v_az, cond_azimuth=pose.azimuth,
            steps=25, guidance=3.0, eta=1.0, generator=torch.Generator().manual_seed(0),
        ).images
    objective = score.objective(backbone, state, query)
    azimuths = torch.arange(0.0, 360.0, 10.0, dtype=torch.float64)
    with torch.no_grad():
        curve = objective(torch.full_like(azimuths, pose.elevation), azimuths).numpy()

    cols = min(n, 8)
    rows_per_side = int(np.ceil(n / cols))
    thumb = 1.45  # inches per thumbnail at 100 dpi: 125 px (the model's images are 32 px, shown without smoothing)
    fig = plt.figure(figsize=(max(11.0, 0.6 + thumb * cols), 3.7 + 2 * (0.35 + thumb) * rows_per_side), dpi=100)
    top, *sides = fig.subfigures(3, 1, height_ratios=[3.7, (0.35 + thumb) * rows_per_side, (0.35 + thumb) * rows_per_side])
    ax_ref, ax_query, ax_curve = top.subplots(1, 3, gridspec_kw={"width_ratios": [1, 1, 2.6], "wspace": 0.4})
    for ax, img, title in ((ax_ref, state.reference.image, "reference"), (ax_query, query.image, "query")):
        ax.imshow(img.permute(1, 2, 0).numpy())
        ax.set_title(title, fontsize=10)
        ax.axis("off")
    ax_curve.plot(azimuths.numpy(), curve, "-o", ms=3)
    ax_curve.axvline(true_az, color="g", ls="--", label=f"truth {true_az:.0f}°")
    est_az = pose.azimuth % 360.0
    ax_curve.axvline(est_az, color="r", ls=":", label=f"estimate {est_az:.0f}°")
    ax_curve.plot([est_az], [float(np.interp(est_az, azimuths.numpy(), curve))], "r*", ms=12)
    ax_curve.set_xlabel(f"candidate azimuth, degrees (elevation {pose.elevation:.0f}°)")
    ax_curve.set_ylabel("loss (lower is better)")
    ax_curve.set_xlim(-8, 368)
    ax_curve.legend(fontsize=8, loc="upper center")
    for k, (sub, title, imgs) in enumerate(zip(sides, ROW_TITLES, (views, from_query))):
        sub.suptitle(f"row {k + 1}: {title}", fontsize=9, x=0.01, ha="left")
        axes = np.atleast_2d(sub.subplots(rows_per_side, cols, squeeze=False))
        for i, a in enumerate(axes.flat):
            a.set_xticks([])
            a.set_yticks([])
            if i >= n:
                a.axis("off")
                continue
            a.imshow(imgs[i].clamp(0, 1).permute(1, 2, 0).numpy(), interpolation="nearest")
            a.set_title(f"{float(v_el[i]):.0f}°/{float(v_az[i]):.0f}°", fontsize=7, pad=2)
    headline, baseline_line = figure_summary(error, baselines)
    top.subplots_adjust(top=0.78)
    top.suptitle(f"gen2sm demo: {headline}\n{baseline_line}", fontsize=10, y=0.985,
                 color="darkgreen" if error < DEMO_THRESHOLD else "darkred")
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path
