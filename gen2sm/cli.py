"""The ``gen2sm`` command line.

::

    gen2sm estimate REF QUERY [--ref-elevation DEG] [--config NAME] [KEY=VALUE ...] [--json] [--devices N --accelerator cpu|gpu|auto]
    gen2sm prepare REF OUT_DIR [--ref-elevation DEG] [--config NAME] [KEY=VALUE ...] [--json] [--export-views DIR]
    gen2sm convert CKPT OUT_DIR [--ema] [--image-encoder DIR] [--original-config YAML]
    gen2sm train RECIPE|CONFIG [KEY=VALUE ...]
    gen2sm train-depth OUT_DIR [--objects N] [--views V] [--steps S]
    gen2sm diagnose [MODEL] [--first-seed S] [--objects N] [--views V] [--predictor NAME ...] [--json]
    gen2sm elevation IMAGE [--mask PATH] [--config NAME] [KEY=VALUE ...] [--json]
    gen2sm demo [--out DIR] [--unknown-elevations]
    gen2sm pairs DATASET [--kind KIND] [--max-pairs N] [--out FILE]
    gen2sm eval DATASET --out RESULTS.jsonl [--config NAME] [KEY=VALUE ...] [--devices N ...]
    gen2sm report RESULTS.jsonl ... [--out DIR]

``REF`` of ``estimate`` is a reference image or a folder written by ``prepare`` (its intermediate
views are then reused, not generated again). ``KEY=VALUE`` are Hydra overrides of the composed
configuration (``--config`` names a preset or a YAML file), exactly as for
``Gen2SM.from_config(NAME, overrides=[...])``, e.g. ``backbone=oracle backbone.mesh=duck n_views=16``.
Errors in the input (bad images, output paths that are files, unknown or mistyped settings, a GPU
asked for where none is) exit with status 2 and a one-line message, checked before any model is
built where they can be; warnings are printed as one line each. Progress bars go to stderr.
Every command's ``--help`` ends with examples (:data:`EXAMPLES`).

``estimate --devices N`` (N > 1) launches Lightning Fabric (DDP, the same launch as ``eval``; CPU
processes talk over gloo) and shards the query's candidate evaluations over the N processes
(:mod:`gen2sm.distributed`, :meth:`gen2sm.Gen2SM.shard`): every rank builds the estimator and
prepares the reference alike (pass a ``prepare`` folder to generate once), only rank 0 prints, in
the same format as one process, with the rows of all ranks together. ``--devices 1`` (the default)
neither imports nor launches Fabric and ignores ``--accelerator`` (the backbone's ``device`` applies).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import warnings
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

__all__ = ["EXAMPLES", "build_parser", "main"]

#: example command lines of each command, shown at the end of its ``--help``; the tests compose the
#: overrides of every one on the installed wheel, and run the ``estimate``, ``prepare`` and
#: ``elevation`` ones with ``backbone=tiny_random`` substituted (``tests/packaging/test_wheel.py``)
EXAMPLES: dict[str, tuple[str, ...]] = {
    "estimate": (
        "gen2sm estimate ref.png query.png --ref-elevation 30 backbone=zero123_xl backbone.path=weights/zero123-xl",
        "gen2sm estimate ref.png query.png --ref-elevation 30 --config light search=cma_sgd score.n_samples=4",
        "gen2sm estimate ref.png query.png --json elevation=one2345 elevation.repeats=2",
        "gen2sm estimate prepared query.png --json",
    ),
    "prepare": (
        "gen2sm prepare ref.png prepared --ref-elevation 30 backbone=zero123_xl backbone.path=weights/zero123-xl",
        "gen2sm prepare ref.png prepared --ref-elevation 30 generator=zero123plus generator.path=weights/zero123plus-v1.2",
        "gen2sm prepare ref.png prepared --ref-elevation 30 n_views=16 --export-views views",
    ),
    "elevation": (
        "gen2sm elevation ref.png backbone=zero123_xl backbone.path=weights/zero123-xl",
        "gen2sm elevation ref.png --json elevation.repeats=2 elevation.matcher=sift",
    ),
    "eval": (
        "gen2sm eval data/gso --out gso.jsonl --config light backbone=zero123_xl backbone.path=weights/zero123-xl",
        "gen2sm eval data/navi --out navi.jsonl --protocol paper --devices 2 backbone=zero123_xl",
        "gen2sm eval data/gso --out essential.jsonl --method essential initializer.matcher=sift",
    ),
    "train": (
        "gen2sm train shipped",
        "gen2sm train shipped_warp trainer.max_steps=100 run_dir=runs/short",
    ),
    "convert": ("gen2sm convert 105000.ckpt weights/zero123-105000",),
    "train-depth": ("gen2sm train-depth runs/depth_net --objects 300 --views 8 --steps 1500",),
    "diagnose": ("gen2sm diagnose", "gen2sm diagnose --predictor model copy sphere splat"),
    "demo": ("gen2sm demo", "gen2sm demo --out demo_out --unknown-elevations"),
    "pairs": ("gen2sm pairs data/gso --out pairs.jsonl",),
    "report": ("gen2sm report gso.jsonl essential.jsonl --out report",),
}


class _HelpFormatter(argparse.HelpFormatter):
    """argparse's formatter, except that paragraphs indented by two spaces (the examples) are kept as written."""

    def _fill_text(self, text: str, width: int, indent: str) -> str:
        return "\n\n".join(para if para.startswith(("  ", "examples:")) else super(_HelpFormatter, self)._fill_text(
            para, width, indent) for para in text.split("\n\n"))


def _epilog(command: str, text: str = "") -> str:
    """A command's epilog: ``text`` (wrapped) and its :data:`EXAMPLES` (as written)."""
    examples = "\n".join(f"  {line}" for line in EXAMPLES.get(command, ()))
    return "\n\n".join(part for part in (text, "examples:\n" + examples) if part) if examples else text


def _add_parser(sub: Any, name: str, **kwargs: Any) -> argparse.ArgumentParser:
    """A sub-command's parser with the shared help formatter and its examples in the epilog."""
    return sub.add_parser(name, formatter_class=_HelpFormatter, epilog=_epilog(name, kwargs.pop("epilog", "")), **kwargs)


def _add_config(p: argparse.ArgumentParser) -> None:
    """``--config``: the preset or YAML file the configuration is composed from (the presets listed from the config folder)."""
    from gen2sm.config import available

    p.add_argument("--config", default="paper", metavar="NAME|YAML",
                   help=f"preset name ({', '.join(available('preset'))}) or a YAML file of the user's (default: paper)")


def _add_quiet(p: argparse.ArgumentParser, help: str = "no progress bars") -> None:
    """``--quiet``: no progress bars."""
    p.add_argument("--quiet", action="store_true", help=help)


def _add_json(p: argparse.ArgumentParser, help: str = "print the result as JSON") -> None:
    """``--json``: print the result as JSON."""
    p.add_argument("--json", action="store_true", help=help)


def _add_pair_sampling(p: argparse.ArgumentParser, seed_help: str, no_self_help: str) -> None:
    """``--kind --max-pairs --seed --no-self``: how a dataset's pairs are read and sampled (as E2VG samples them)."""
    p.add_argument("--kind", default="auto", choices=("auto", "gso", "navi", "folder"), help="layout (default: detected)")
    p.add_argument("--max-pairs", type=int, default=20, help="pairs per object (default 20, as E2VG)")
    p.add_argument("--seed", type=int, default=0, help=seed_help)
    p.add_argument("--no-self", action="store_true", help=no_self_help)


def _add_common(p: argparse.ArgumentParser) -> None:
    """The options of the commands that prepare a reference (``estimate``, ``prepare``), and the overrides epilog."""
    _add_config(p)
    p.add_argument("--ref-elevation", type=float, default=None, metavar="DEG", help="reference camera elevation, degrees")
    p.add_argument("--ref-mask", default=None, metavar="PATH|auto",
                   help="reference object mask file, or 'auto' (the configured masker: masker=grabcut, no weights, by default; "
                   "masker=rembg masker.model_path=FILE); default: the alpha channel, else the non-white pixels on a white "
                   "background, else auto")
    p.add_argument("--save-masks", default=None, metavar="DIR",
                   help="write the mask used for each image as DIR/<image stem>_mask.png (8-bit, 255 = object, the image's resolution)")
    _add_quiet(p)


#: the epilog of the commands that take configuration overrides
_OVERRIDES_EPILOG = ("KEY=VALUE arguments after the positional ones are configuration overrides, e.g. "
                     "backbone=oracle backbone.mesh=duck n_views=16 score.n_samples=4 search=cma_sgd")


def _estimate_parser(sub: Any) -> None:
    """``gen2sm estimate REF QUERY``."""
    est = _add_parser(
        sub, "estimate", epilog=_OVERRIDES_EPILOG,
        usage="gen2sm estimate [options] REF QUERY [KEY=VALUE ...]",
        help="estimate the query's viewpoint relative to the reference",
        description="Estimate the query camera's elevation and azimuth relative to the reference, and the relative rotation.",
    )
    est.add_argument("ref", metavar="REF", help="reference image, or a folder written by 'gen2sm prepare'")
    est.add_argument("query", metavar="QUERY", help="query image")
    est.add_argument("--query-elevation", type=float, default=None, metavar="DEG", help="initial query elevation, if known")
    est.add_argument("--query-mask", default=None, metavar="PATH|auto", help="query object mask file, or 'auto' (as --ref-mask)")
    _add_json(est)
    est.add_argument("--trace", action="store_true", help="with --json: include every evaluated candidate")
    est.add_argument("--devices", default="1", metavar="N",
                     help="processes/devices to shard the query's candidate evaluations over (Lightning Fabric, DDP; "
                     "'auto': all of the accelerator's); default 1: one process, no Fabric")
    est.add_argument("--accelerator", default="cpu", choices=("cpu", "gpu", "auto"),
                     help="with --devices > 1: Lightning Fabric accelerator (default cpu: processes over gloo; gpu: one GPU per "
                     "process, the backbone on it with backbone.device=auto or cuda)")
    _add_common(est)


def _prepare_parser(sub: Any) -> None:
    """``gen2sm prepare REF OUT_DIR``."""
    prep = _add_parser(
        sub, "prepare", epilog=_OVERRIDES_EPILOG,
        usage="gen2sm prepare [options] REF OUT_DIR [KEY=VALUE ...]",
        help="generate and save a reference's intermediate views for reuse",
        description="Prepare a reference once (the expensive generation) and save it to OUT_DIR. Without "
        "--ref-elevation (and none known to the image) its elevation is estimated with elevation=one2345, as in 'estimate'.",
    )
    prep.add_argument("ref", metavar="REF", help="reference image")
    prep.add_argument("out_dir", metavar="OUT_DIR", help="folder to write (state.safetensors, state.json, a contact sheet)")
    prep.add_argument("--export-views", metavar="DIR", default=None,
                      help="also write the intermediate views as generator=files reads them (views.json + PNGs)")
    _add_common(prep)
    _add_json(prep, help='print {"views": [{"elevation": ..., "azimuth": ...}, ...], ...} as one JSON object (nothing else on stdout)')


def _convert_parser(sub: Any) -> None:
    """``gen2sm convert CKPT OUT_DIR``."""
    conv = _add_parser(
        sub, "convert",
        help="convert an original Zero123 checkpoint (.ckpt) to a diffusers-format folder",
        description="Convert an original LDM Zero123 checkpoint (105000.ckpt, zero123-xl.ckpt, stable_zero123.ckpt) "
        "to a diffusers-format folder for backbone.path=OUT_DIR. The checkpoint is read with weights_only=True.",
    )
    conv.add_argument("ckpt", metavar="CKPT", help="original checkpoint (.ckpt, or .safetensors holding its state dict)")
    conv.add_argument("out_dir", metavar="OUT_DIR", help="folder to write")
    conv.add_argument("--ema", action="store_true", help="use the EMA weights of the UNet (the official Gen2SM code does not)")
    conv.add_argument("--image-encoder", default=None, metavar="DIR", help="CLIPVisionModelWithProjection folder, if the checkpoint has no CLIP tower")
    conv.add_argument("--original-config", default=None, metavar="YAML", help="original LDM config (default: Zero123's)")
    conv.add_argument("--layout", default="cc_projection", choices=["cc_projection", "clip_camera_projection"],
                      help="the written folder's camera-projection layout: cc_projection (default; the kxic/zero123-* "
                      "folders' layout, weights projection.*) or clip_camera_projection (the bennyguo/zero123-*-diffusers "
                      "layout, weights proj.*)")
    conv.add_argument("--dtype", default="float32", choices=["float32", "float16", "bfloat16"],
                      help="dtype of the written weights (default float32)")


def _train_parser(sub: Any) -> None:
    """``gen2sm train CONFIG``."""
    from gen2sm.training.train import recipes

    train = _add_parser(
        sub, "train",
        usage="gen2sm train RECIPE|CONFIG [KEY=VALUE ...]",
        help="train gen2sm's small novel-view model (resumable)",
        description="Train the small Zero123-style model with a curriculum on rendered procedural objects "
        "(see gen2sm.training.train). Running the same command again resumes from the last checkpoint. "
        "KEY=VALUE arguments override the recipe's settings (OmegaConf dot notation).",
    )
    train.add_argument("config", metavar="RECIPE|CONFIG",
                       help=f"a training recipe shipped in the package ({', '.join(recipes())}; "
                       "gen2sm/training/recipes/) or a training YAML file")


def _train_depth_parser(sub: Any) -> None:
    """``gen2sm train-depth OUT_DIR``."""
    tdepth = _add_parser(
        sub, "train-depth",
        help="train the small depth network of a depth-reprojection pathway (minutes on a CPU)",
        description="Render prepared views of procedural objects with their depth, train gen2sm.backbones.depth.DepthNet "
        "(log-depth L1 on the object's pixels) and report its median relative error on held-out objects.",
    )
    tdepth.add_argument("out", metavar="OUT_DIR", help="folder for the network (config.json, model.safetensors)")
    tdepth.add_argument("--first-seed", type=int, default=20, help="first training object (default 20: the main model's wide set)")
    tdepth.add_argument("--objects", type=int, default=300, help="training objects (default 300)")
    tdepth.add_argument("--views", type=int, default=8, help="views per object (default 8)")
    tdepth.add_argument("--steps", type=int, default=1500, help="optimiser steps (default 1500)")
    tdepth.add_argument("--held-out", type=int, default=20, help="held-out objects procedural:100000+ for the error (default 20)")
    tdepth.add_argument("--seed", type=int, default=0, help="seed of the training views and of the optimiser (default 0)")


def _diagnose_parser(sub: Any) -> None:
    """``gen2sm diagnose [MODEL]``."""
    diag = _add_parser(
        sub, "diagnose",
        help="measure whether a model sees the camera (the pose-sensitivity gap)",
        description="Render held-out pairs of procedural objects and print the pose-sensitivity gap per timestep: "
        "the relative drop of the noise-prediction error at the true relative pose against poses rotated by 45..315 degrees.",
    )
    diag.add_argument("model", metavar="MODEL", nargs="?", default="shipped",
                      help="a model folder (diffusers format), or 'shipped' for the model shipped with gen2sm (default)")
    diag.add_argument("--first-seed", type=int, default=100000, help="seed of the first procedural object (default 100000: never trained on)")
    diag.add_argument("--objects", type=int, default=20, help="number of objects (default 20)")
    diag.add_argument("--views", type=int, default=4, help="views per object (default 4); pairs are all ordered pairs")
    diag.add_argument("--seed", type=int, default=123, help="seed of the viewpoints and the noise")
    diag.add_argument("--predictor", nargs="+", metavar="NAME", default=None,
                      choices=("model", "copy", "sphere", "plane", "splat", "splat_pred", "camera_splat"),
                      help="also measure what geometry alone gives on the same pairs (the ceilings): 'copy' the condition, "
                      "the 'sphere' proxy warp, a 'plane' splat, the true-depth 'splat'; 'model' is the model itself")
    diag.add_argument("--depth-net", metavar="FOLDER", default=None,
                      help="a depth-network folder (gen2sm train-depth) for the splat_pred and camera_splat predictors (default: the model's own depth/ sub-folder when it has one)")
    _add_json(diag)


def _elevation_parser(sub: Any) -> None:
    """``gen2sm elevation IMAGE``."""
    elev = _add_parser(
        sub, "elevation", epilog=_OVERRIDES_EPILOG,
        usage="gen2sm elevation [options] IMAGE [KEY=VALUE ...]",
        help="estimate the camera elevation of one image (One-2-3-45 by default)",
        description="Estimate the elevation of the camera of one image of an object with the configured elevation "
        "estimator (elevation=one2345 unless an elevation= override names another), with the same configuration "
        "overrides as 'estimate', e.g. backbone=oracle backbone.mesh=duck elevation.repeats=1.",
    )
    elev.add_argument("image", metavar="IMAGE", help="the image")
    elev.add_argument("--mask", default=None, metavar="PATH", help="object mask (default: alpha or non-white)")
    _add_json(elev, help='print {"elevation": degrees, ...} as JSON')
    _add_config(elev)
    _add_quiet(elev)


def _demo_parser(sub: Any) -> None:
    """``gen2sm demo``."""
    demo = _add_parser(
        sub, "demo",
        help="run the whole pipeline with the shipped model on the shipped example pair",
        description="Estimate the pose of the shipped example query against the shipped reference with the shipped "
        "small model on the CPU, print the estimate and its error, and write a figure.",
    )
    demo.add_argument("--out", default="gen2sm_demo", metavar="DIR", help="folder for the figure and the result (default gen2sm_demo)")
    _add_quiet(demo)
    demo.add_argument("--unknown-elevations", action="store_true",
                      help="nobody knows an elevation: estimate both with elevation=one2345 (default: the true ones)")


def _pairs_parser(sub: Any) -> None:
    """``gen2sm pairs DATASET``."""
    pairs = _add_parser(
        sub, "pairs",
        help="sample evaluation pairs of a dataset as E2VG does (GSO, NAVI, or gen2sm's folder format)",
        description="Read a posed dataset (E2VG's GSO renders or NAVI v1.0, or folders with poses.json or a COLMAP "
        "text model; gen2sm.data.folder) and write its (reference, query) pairs as JSON lines: up to --max-pairs per "
        "object from the dataset's reference view, seeded as E2VG samples them.",
    )
    pairs.add_argument("dataset", help="the dataset root (or one object folder)")
    _add_pair_sampling(pairs, seed_help="the shuffle's seed (default 0, as E2VG)",
                       no_self_help="drop a self-pair (reference = query) that E2VG's sampling keeps")
    pairs.add_argument("--out", default=None, metavar="FILE", help="write the JSON lines here (default: standard output)")


def _eval_parser(sub: Any) -> None:
    """``gen2sm eval DATASET --out RESULTS.jsonl``."""
    ev = _add_parser(
        sub, "eval", epilog=_OVERRIDES_EPILOG,
        usage="gen2sm eval [options] DATASET --out RESULTS.jsonl [KEY=VALUE ...]",
        help="evaluate on a posed dataset (resumable; one or many devices through Lightning Fabric)",
        description="Estimate every pair of a dataset (GSO, NAVI or folder format, pairs sampled as E2VG does; or a "
        "'gen2sm pairs' file) and write one JSON line per pair as soon as it is done. Rerunning the same command "
        "resumes: finished pairs are skipped, none is written twice. Pairs are sharded by reference over the "
        "processes (see gen2sm.eval.runner).",
    )
    ev.add_argument("dataset", help="dataset root, one object folder, or a pairs file (.jsonl) from 'gen2sm pairs'")
    ev.add_argument("--out", required=True, metavar="FILE", help="results file (.jsonl), created or completed")
    _add_config(ev)
    _add_pair_sampling(ev, seed_help="the pair shuffle's seed (default 0, as E2VG)",
                       no_self_help="drop a self-pair (reference = query)")
    ev.add_argument("--unknown-elevations", action="store_true",
                    help="give the views no elevation even where the dataset knows it (use with elevation=one2345)")
    from gen2sm.config import available

    ev.add_argument("--protocol", default=None, choices=available("protocol"),
                    help="the authors' evaluation protocol (gen2sm.eval.protocol): elevations estimated by One-2-3-45 at "
                    "the official settings, none given; the query with the reference's intrinsics; recorded in the "
                    "results header (default: gen2sm's evaluation)")
    ev.add_argument("--loftr-weights", default=None, metavar="FILE",
                    help="with --protocol: One-2-3-45's LoFTR weights (indoor_ds_new.ckpt) for the elevation matcher (default SIFT)")
    ev.add_argument("--method", default=None, metavar="NAME",
                    help="run an initializer alone as the estimator (a baseline: essential, vggt; its settings as "
                    "initializer.KEY=VALUE): no diffusion model; refused pairs count as misses (default: Gen2SM)")
    ev.add_argument("--limit", type=int, default=None, help="only the first N pairs")
    ev.add_argument("--name", default=None, help="row name in reports (default: the results file's stem)")
    ev.add_argument("--accelerator", default="cpu", help="Lightning Fabric accelerator: cpu, gpu, auto (default cpu)")
    ev.add_argument("--devices", default="1", help="processes/devices per node (default 1)")
    ev.add_argument("--num-nodes", type=int, default=1, help="nodes (default 1)")
    ev.add_argument("--strategy", default="auto", help="Lightning Fabric strategy (default auto: DDP when several)")
    _add_quiet(ev, help="no progress bar")


def _report_parser(sub: Any) -> None:
    """``gen2sm report RESULTS ...``."""
    report = _add_parser(
        sub, "report",
        help="the paper's Tables 1-2 and plots from evaluation results (JSON lines)",
        description="Read results files (JSON lines: a header, then one line per pair with its rotation error) and "
        "write Table 1 and Table 2 of the paper in markdown and CSV (one row per file; accuracies per object, then "
        "averaged over objects) and PNG plots: error CDF, accuracy vs viewpoint change, per-object accuracy, and a "
        "contact sheet of the worst pairs.",
    )
    report.add_argument("results", nargs="+", help="results files (.jsonl)")
    report.add_argument("--out", default="gen2sm_report", metavar="DIR", help="output folder (default gen2sm_report)")
    report.add_argument("--delta", default="rotation", choices=("rotation", "camera"),
                        help="the viewpoint change δ that splits Table 2: the relative rotation's angle (default) or the "
                        "angle between the cameras' optical axes (the paper defines neither)")
    report.add_argument("--paper-rows", action="store_true",
                        help="also print Tables 1-2 in the paper's layout with its published rows (labelled) beside the runs")


#: the functions that add each sub-command's parser, in the order ``gen2sm --help`` lists the commands
_SUBCOMMANDS: tuple[Callable[[Any], None], ...] = (
    _estimate_parser, _prepare_parser, _convert_parser, _train_parser, _train_depth_parser, _diagnose_parser,
    _elevation_parser, _demo_parser, _pairs_parser, _eval_parser, _report_parser,
)


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of the ``gen2sm`` command: the top-level options and one sub-parser per command."""
    from gen2sm import __version__

    parser = argparse.ArgumentParser(
        prog="gen2sm",
        description="Single-view object pose estimation by two-side generating and matching (Gen2SM).",
        epilog="Run 'gen2sm COMMAND --help' for the options of a command.",
    )
    parser.add_argument("--version", action="version", version=f"gen2sm {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for add in _SUBCOMMANDS:
        add(sub)
    return parser


def _elevation(args: argparse.Namespace) -> int:
    """``gen2sm elevation``: the elevation of one image, with ``elevation=one2345`` unless an override names another."""
    from gen2sm.images import load_view

    if not _overrides_choose(args.overrides, "elevation"):
        args.overrides = ["elevation=one2345", *args.overrides]
    masker = _masker(_check_config(args))
    view = load_view(args.image, mask=args.mask, masker=masker)  # the image first: a bad one is reported before any model is built
    est = _estimator(args, masker)
    if not est.elevation.estimates:
        raise ValueError(f"elevation={est.elevation.name} estimates nothing; use elevation=one2345")
    found = est.estimate_elevation(view)
    if args.json:
        print(json.dumps({"image": view.name, **found.to_dict()}, indent=1))
    else:
        print(f"elevation {found.elevation:.1f}° ({found.method}, {found.seconds:.1f} s)")
    return 0


def _eval(args: argparse.Namespace) -> int:
    from gen2sm.eval.runner import run_eval

    devices = _estimate_devices(args.devices)
    _check_accelerator(args.accelerator, devices)
    _check_file(args.out, "--out")
    first_rank = int(os.environ.get("LOCAL_RANK", "0")) == 0 and int(os.environ.get("NODE_RANK", "0")) == 0
    if args.protocol is not None and first_rank and not args.quiet:
        _say_protocol(args)
    out = run_eval(
        args.dataset, args.out, args.config, args.overrides, kind=args.kind, max_pairs=args.max_pairs, seed=args.seed,
        include_self=not args.no_self, known_elevations=not args.unknown_elevations, limit=args.limit, name=args.name,
        accelerator=args.accelerator, devices=devices, num_nodes=args.num_nodes, strategy=args.strategy,
        progress=not args.quiet, protocol=args.protocol, loftr_weights=args.loftr_weights, method=args.method,
    )
    if first_rank:
        from gen2sm.eval.metrics import pose_metrics
        from gen2sm.eval.report import read_results

        _, rows = read_results(out)
        m = pose_metrics([r["rotation_error"] for r in rows], [r["object"] for r in rows])
        refused = sum(1 for r in rows if r.get("refused") is not None)
        note = f" ({refused} refused, counted as misses)" if refused else ""
        print(f"{len(rows)} pairs in {out}{note}: acc@15 {m['acc15']:.1%}, acc@30 {m['acc30']:.1%} (per object), "
              f"median {m['median']:.1f}°; tables: gen2sm report {out}")
    return 0


def _say_protocol(args: argparse.Namespace) -> None:
    """``eval --protocol``: say on standard error which dataset kind it detected and the elevation repeats that follow."""
    from gen2sm.data.datasets import detect_kind
    from gen2sm.eval.protocol import ONE2345_REPEATS, get_protocol

    chosen = get_protocol(args.protocol, args.dataset, args.kind, args.loftr_weights)
    if args.kind != "auto":
        how = f"--kind {args.kind}"
    else:
        try:
            how = f"detected: a {detect_kind(args.dataset)} layout"
        except ValueError:
            how = "not a dataset folder (a pairs file?)"
    others = ", ".join(f"{k} {v}" for k, v in ONE2345_REPEATS.items())
    print(f"gen2sm: --protocol {chosen.name}: dataset kind '{chosen.dataset_kind}' ({how}), so One-2-3-45 runs "
          f"{ONE2345_REPEATS[chosen.dataset_kind]} repeats per elevation (by kind: {others}); pass --kind to choose",
          file=sys.stderr)


def _demo(args: argparse.Namespace) -> int:
    """``gen2sm demo``: :func:`gen2sm.demo.run_demo`."""
    from gen2sm.demo import run_demo

    _check_folder(args.out, "--out")
    run_demo(args.out, progress=not args.quiet, unknown_elevations=args.unknown_elevations)
    return 0


def _report(args: argparse.Namespace) -> int:
    from gen2sm.eval.report import write_report

    _check_folder(args.out, "--out")
    rows = write_report(args.results, args.out, delta=args.delta, paper_rows=args.paper_rows)
    print((Path(args.out) / "table1.md").read_text(), end="")
    if args.paper_rows:
        print("\n" + (Path(args.out) / "paper_tables.md").read_text(), end="")
    print(f"{len(rows)} row(s); tables and plots in {args.out}")
    return 0


def _pairs(args: argparse.Namespace) -> int:
    from gen2sm.data.datasets import dataset_pairs, pair_to_dict

    if args.max_pairs < 1:
        raise ValueError("--max-pairs must be >= 1")
    if args.out:
        _check_file(args.out, "--out")
    found = dataset_pairs(args.dataset, args.kind, args.max_pairs, args.seed, include_self=not args.no_self)
    lines = "".join(json.dumps(pair_to_dict(p)) + "\n" for p in found)
    if args.out:
        Path(args.out).write_text(lines)
        objects = len({p.object for p in found})
        print(f"{len(found)} pairs of {objects} objects written to {args.out}")
    else:
        sys.stdout.write(lines)
    return 0


def _diagnose(args: argparse.Namespace) -> int:
    from gen2sm.backbones.auto import load_backbone
    from gen2sm.backbones.shipped import shipped_path
    from gen2sm.eval.diagnose import diagnose_objects

    if args.objects < 1 or args.views < 2:
        raise ValueError("--objects must be >= 1 and --views >= 2")
    path = shipped_path() if args.model == "shipped" else Path(args.model)
    backbone = load_backbone(path)
    objs = [f"procedural:{args.first_seed + i}" for i in range(args.objects)]
    if args.predictor:
        return _ceilings(args, backbone, path, objs)
    res = diagnose_objects(backbone, objs, args.views, seed=args.seed, progress=True)
    if args.json:
        print(json.dumps({"model": str(path), "objects": objs, **res.to_dict()}, indent=1))
    else:
        print(f"model {path}; objects procedural:{args.first_seed}..{args.first_seed + args.objects - 1}, {args.views} views each")
        print(res.table())
    return 0


def _ceilings(args: argparse.Namespace, backbone, path: Path, objs: list[str]) -> int:
    """``gen2sm diagnose --predictor ...``: the model and the non-learned predictors on the same pairs."""
    from gen2sm.data.view_bank import render_prepared
    from gen2sm.eval.ceilings import ceilings, model_sensitivity, pairs_of

    size = backbone.capabilities.image_size
    views = render_prepared(objs, args.views, seed=args.seed, size=size, progress=True)
    pairs = pairs_of(views)
    rows: dict[str, dict] = {}
    timesteps = (200, 400, 600, 800)
    if "model" in args.predictor:
        rows["model"] = model_sensitivity(backbone, views, pairs, timesteps=timesteps, seed=args.seed).to_dict()
    depth_net = getattr(backbone, "depth_net", None)  # a camera_splat model's own, unless one is named
    if args.depth_net:
        from gen2sm.backbones.depth import DepthNet

        depth_net = DepthNet.from_pretrained(args.depth_net)
    rows.update(ceilings(views, pairs, [p for p in args.predictor if p != "model"], depth_net=depth_net))
    if args.json:
        print(json.dumps({"model": str(path), "objects": objs, "pairs": len(pairs[0]), "rows": rows}, indent=1))
        return 0
    print(f"model {path}; objects {objs[0]}..{objs[-1]}, {args.views} views each, {len(pairs[0])} pairs; "
          "gap (rank-1; chance 0.125). Predictors ignore x_t: their gap is the same at every t (eps or x0 weighting alike)")
    print(f"{'':>12} " + " ".join(f"{'t=' + str(t):>16}" for t in timesteps))
    for name, r in rows.items():
        if "timesteps" in r:
            cells = [f"{100 * g:6.1f}% ({k:.2f})" for g, k in zip(r["gap"], r["rank1"])]
        else:
            cells = [f"{100 * r['gap']:6.1f}% ({r['rank1']:.2f})"] * len(timesteps)
        print(f"{name:>12} " + " ".join(f"{c:>16}" for c in cells))
    return 0


def _train_depth(args: argparse.Namespace) -> int:
    """``gen2sm train-depth``: train a depth network on procedural objects and report its held-out error."""
    import torch

    from gen2sm.training.depth import depth_data, depth_error, train_depth

    if args.objects < 1 or args.views < 1 or args.steps < 1 or args.held_out < 1:
        raise ValueError("--objects, --views, --steps and --held-out must be positive")
    _check_folder(args.out, "OUT_DIR")
    torch.manual_seed(args.seed)
    train = depth_data([f"procedural:{args.first_seed + i}" for i in range(args.objects)], args.views, seed=args.seed)
    held = depth_data([f"procedural:{100000 + i}" for i in range(args.held_out)], 4, seed=123)
    net, history = train_depth(*train, steps=args.steps, seed=args.seed)
    err = depth_error(net, *held)
    info = {"objects": f"procedural:{args.first_seed}..{args.first_seed + args.objects - 1}", "views": args.views,
            "steps": args.steps, "final_loss": history[-1], "held_out_median_relative_error": err,
            "held_out": f"procedural:100000..{100000 + args.held_out - 1} (4 views, seed 123)"}
    net.save(args.out, info)
    print(f"depth network in {args.out}: median relative depth error {100 * err:.1f}% on {args.held_out} held-out objects "
          f"(final training loss {history[-1]:.4f})")
    return 0


def _first_existing(path: Path) -> Path | None:
    """``path`` or the nearest folder above it that exists (``None`` if none does)."""
    return next((above for above in (path, *path.parents) if above.exists()), None)


def _check_folder(path: str | os.PathLike, option: str) -> None:
    """Refuse an output folder that cannot be made: the path, or a folder above it, is an existing file.

    Raises:
        ValueError: naming the option, the path and what is in the way.
    """
    p = Path(path)
    above = _first_existing(p)
    if above is None:
        return
    if not above.is_dir():
        where = "is a file" if above == p else f"is under '{above}', which is a file"
        raise ValueError(f"{option} '{path}' {where}; name a folder (it is created if missing)")
    if not os.access(above, os.W_OK | os.X_OK):
        raise ValueError(f"{option} '{path}': the folder '{above}' is not writable; name another folder")


def _check_file(path: str | os.PathLike, option: str) -> None:
    """Refuse an output file that cannot be written: an existing folder, or a path under a file.

    Raises:
        ValueError: naming the option, the path and what is in the way.
    """
    if Path(path).is_dir():
        raise ValueError(f"{option} '{path}' is a folder; name a file")
    above = _first_existing(Path(path).parent)
    if above is not None and not above.is_dir():
        raise ValueError(f"{option} '{path}' is under '{above}', which is a file; name a file in a folder")


def _check_accelerator(accelerator: str, devices: int | str) -> None:
    """Refuse ``--accelerator gpu|cuda`` where torch sees no GPU, or fewer GPUs than ``--devices`` asks for.

    Checked before anything is built or launched (Lightning Fabric would fail with a traceback).

    Raises:
        ValueError: naming the option and what to do instead.
    """
    if str(accelerator) not in ("gpu", "cuda"):
        return
    import torch

    found = torch.cuda.device_count() if torch.cuda.is_available() else 0
    if found == 0:
        raise ValueError(f"--accelerator {accelerator}: torch sees no CUDA GPU on this machine "
                         "(torch.cuda.is_available() is False); use --accelerator cpu")
    if isinstance(devices, int) and devices > found:
        raise ValueError(f"--devices {devices} --accelerator {accelerator}: only {found} GPU(s) are visible; "
                         f"use --devices {found} or fewer")


def _check_config(args: argparse.Namespace) -> Any:
    """Compose ``--config`` and the overrides without building anything, so that a bad setting is
    reported before any image is read or model built (:func:`gen2sm.config.compose` raises it); returns
    the composed config.

    ``estimate`` and ``prepare`` add ``elevation=one2345`` later when the reference turns out to have no
    elevation (:func:`_assume`), so ``elevation.*`` settings without ``elevation=`` are also tried with it.
    """
    from gen2sm.config import compose

    try:
        return compose(args.config, args.overrides)
    except ValueError:
        if _overrides_choose(args.overrides, "elevation"):
            raise
        return compose(args.config, ["elevation=one2345", *args.overrides])


def _masker(cfg: Any) -> Any:
    """The configured automatic masker (the ``masker`` node of ``cfg``; ``--ref-mask auto``), or ``None`` (GrabCut)
    without one. It is built when an image first needs it, so that a bad image is refused before a masker's
    model (``masker=rembg``) is loaded, and an image that needs none loads none."""
    if not cfg.get("masker"):
        return None
    from hydra.utils import get_object

    from gen2sm.config import instantiate_node
    from gen2sm.masks import Masker

    try:
        label = str(getattr(get_object(str(cfg.masker.get("_target_"))), "name", "masker"))
    except Exception:  # a bad target: reported with its cause when the masker is built
        label = "masker"

    class ConfiguredMasker(Masker):
        """The ``masker`` node of the configuration, built on first use."""

        name = label
        built: Masker | None = None

        def masker(self) -> Masker:
            if self.built is None:
                self.built = instantiate_node(cfg, "masker", Masker)
            return self.built

        def segment(self, rgb: Any) -> Any:
            return self.masker().segment(rgb)

        def __call__(self, image: Any, name: str = "the image") -> Any:
            return self.masker()(image, name)

        def identity(self) -> dict:
            return self.masker().identity()

    return ConfiguredMasker()


def _estimator(args: argparse.Namespace, masker: Any = None):
    """The :class:`gen2sm.Gen2SM` of ``--config`` and the overrides (no progress bars with ``--quiet``), with
    ``masker`` (already built from the same config) instead of building the config's again."""
    from gen2sm.estimator import Gen2SM

    overrides = list(args.overrides)
    if args.quiet:
        overrides.append("progress=false")
    return Gen2SM.from_config(args.config, overrides, masker=masker)


def _overrides_choose(overrides: Sequence[str], group: str) -> bool:
    """Whether the overrides choose (or add, or delete) the config group ``group``, e.g. ``elevation=one2345``."""
    return any(o.split("=", 1)[0].lstrip("+~") == group for o in overrides)


def _reference_view(args: argparse.Namespace, masker: Any = None) -> Any:
    """The reference image as a view (``None`` for a folder written by ``gen2sm prepare``), ``masker`` its automatic masker."""
    from gen2sm.images import load_view

    if Path(args.ref).is_dir():
        if args.ref_elevation is not None:
            raise ValueError("--ref-elevation cannot change a prepared reference; prepare it again instead")
        return None
    return load_view(args.ref, mask=args.ref_mask, elevation=args.ref_elevation, masker=masker)


def _assume(args: argparse.Namespace, ref_view: Any, query: Any) -> None:
    """What ``gen2sm estimate`` assumes for photos, said on standard error (unless ``--quiet``).

    A reference without an elevation (no ``--ref-elevation``, and none known to the image) and no
    ``elevation=`` override: ``elevation=one2345`` estimates it (and the query's start). Each image's
    mask method and the source of its K are stated.
    """
    said = []
    chosen = _overrides_choose(args.overrides, "elevation")
    if ref_view is not None and ref_view.elevation is None and not chosen:
        args.overrides = ["elevation=one2345", *args.overrides]
        said.append("no reference elevation given: estimated by One-2-3-45 (elevation=one2345; pass --ref-elevation DEG "
                    "if you know it)")
    for view in (ref_view, query):
        if view is None or not view.original:
            continue
        K = view.original["K"]
        source = {"exif": "the photo's EXIF focal length"}.get(view.meta.get("K_from"), "the image's metadata" if "K" in view.meta
                                                                  else "assumed (f = image diagonal, centred)")
        said.append(f"{view.name}: mask from {view.original.get('mask_method', 'given')}, K {source}: f = {K[0][0]:.0f} px")
    if said and not args.quiet:
        print("\n".join(f"gen2sm: {line}" for line in said), file=sys.stderr)


def _reference(est, args: argparse.Namespace, view: Any = None):
    """The reference state: a folder written by ``gen2sm prepare`` loaded, or the reference image (``view``) prepared."""
    from gen2sm.scores.state import ReferenceState

    view = view if view is not None else _reference_view(args, est.masker)
    if view is None:
        return ReferenceState.load(args.ref)
    _save_mask(view, args)
    return est.prepare_reference(view)


def _save_mask(view: Any, args: argparse.Namespace) -> None:
    """``--save-masks DIR``: the mask ``view`` was cut with, at its image's resolution, as ``DIR/<stem>_mask.png``."""
    folder = getattr(args, "save_masks", None)
    if folder is None or not view.original:
        return
    from PIL import Image

    from gen2sm.pixels import mask_to_uint8

    Path(folder).mkdir(parents=True, exist_ok=True)
    stem = Path(str(view.name)).stem or "image"
    path = Path(folder) / f"{stem}_mask.png"
    Image.fromarray(mask_to_uint8(view.original["mask"])).save(path)
    if not getattr(args, "json", False) and not getattr(args, "quiet", False):
        print(f"{view.name}: mask by {view.original.get('mask_method', 'given')} -> {path}", file=sys.stderr)


def _run(argv: Sequence[str] | None) -> int:
    """Parse ``argv`` and run its command; returns the exit status (errors in the input raise ``ValueError``)."""
    parser = build_parser()
    args, extra = parser.parse_known_args(argv)
    if args.command is None:
        parser.print_help()
        return 0
    for o in extra:
        if o.startswith("-") or "=" not in o:
            raise ValueError(f"unexpected argument {o!r}: overrides are KEY=VALUE (e.g. score.n_samples=4)")
    args.overrides = extra
    if args.command == "convert":
        if extra:
            raise ValueError(f"convert takes no overrides, got {extra}")
        from gen2sm.backbones.base import resolve_dtype
        from gen2sm.backbones.convert import convert_checkpoint

        _check_folder(args.out_dir, "OUT_DIR")
        out = convert_checkpoint(
            args.ckpt, args.out_dir, ema=args.ema, original_config=args.original_config,
            image_encoder=args.image_encoder, layout=args.layout, dtype=resolve_dtype(args.dtype),
        )
        print(f"converted {Path(args.ckpt).name} ({'EMA' if args.ema else 'non-EMA'} UNet weights) to {out}")
        return 0
    if args.command == "train":
        from gen2sm.training.train import main as train_main

        train_main(args.config, extra)
        return 0
    handlers = {"train-depth": _train_depth, "diagnose": _diagnose, "report": _report, "pairs": _pairs, "demo": _demo}
    if args.command in handlers:  # the commands that take no KEY=VALUE overrides
        if extra:
            raise ValueError(f"{args.command} takes no overrides, got {extra}")
        return handlers[args.command](args)
    if args.command == "elevation":
        return _elevation(args)
    if args.command == "eval":
        return _eval(args)
    if args.command == "estimate":
        return _estimate(args)
    if args.command == "prepare":
        return _prepare(args)
    raise AssertionError(f"unhandled command {args.command!r}")  # pragma: no cover (argparse knows every command)


def _prepare(args: argparse.Namespace) -> int:
    """``gen2sm prepare``: the outputs and the config checked, the image read, then the model built and the reference prepared."""
    from gen2sm.images import load_view

    for option, folder in (("OUT_DIR", args.out_dir), ("--export-views", args.export_views), ("--save-masks", args.save_masks)):
        if folder is not None:
            _check_folder(folder, option)
    if Path(args.ref).is_dir():
        raise ValueError(f"REF '{args.ref}' is a folder; 'prepare' takes a reference image (a prepared folder is "
                         "already prepared: pass it to 'gen2sm estimate')")
    masker = _masker(_check_config(args))
    # the image first: a refused image or mask is reported before any model is built
    ref_view = load_view(args.ref, mask=args.ref_mask, elevation=args.ref_elevation, masker=masker)
    _assume(args, ref_view, None)  # no elevation: estimated, as 'estimate' does
    est = _estimator(args, masker)
    state = _reference(est, args, ref_view)
    folder = state.save(args.out_dir)
    exported = state.export_views(args.export_views) if args.export_views else None
    if args.json:
        out = {"reference": state.reference.name, "out_dir": str(folder), "elevation": state.elevation,
               "elevations": state.info.get("elevation"), "generator": state.generator,
               "licenses": est.licenses(), "views": state.viewpoints()}
        if exported is not None:
            out["exported_views"] = str(exported)
        print(json.dumps(out, indent=1))
        return 0
    n = state.n_views
    print(f"prepared {Path(args.ref).name} (elevation {state.elevation:g}°, {n} intermediate views) in {folder}")
    if exported is not None:
        print(f"wrote the intermediate views for generator=files to {exported}")
    return 0


def _estimate_devices(value: str) -> int | str:
    """``--devices`` of ``estimate``: a positive integer, or ``"auto"``.

    Raises:
        ValueError: anything else.
    """
    text = str(value).strip()
    if text == "auto":
        return text
    if not text.isdigit() or int(text) < 1:
        raise ValueError(f"--devices must be a positive integer or 'auto', got {value!r}")
    return int(text)


def _estimate(args: argparse.Namespace) -> int:
    """``gen2sm estimate``: on one process, or sharded over the processes of a Lightning Fabric launch (module docstring)."""
    from gen2sm.images import load_view

    devices = _estimate_devices(args.devices)
    if devices != 1:
        _check_accelerator(args.accelerator, devices)
    if args.save_masks is not None:
        _check_folder(args.save_masks, "--save-masks")
    masker = _masker(_check_config(args))
    # the images first: a refused mask (or a bad file) is reported before any model is loaded
    ref_view = _reference_view(args, masker)
    query = load_view(args.query, mask=args.query_mask, elevation=args.query_elevation, masker=masker)
    _assume(args, ref_view, query)
    fabric = None
    if devices != 1:
        from gen2sm.eval.runner import launch_fabric

        fabric = launch_fabric(args.accelerator, devices, 1, "ddp")  # every rank runs this command from the start
    est = _estimator(args, masker)
    if fabric is not None:
        est.shard(fabric)
        if fabric.global_rank > 0:
            est.progress = False  # one set of progress bars
    state = _reference(est, args, ref_view)
    if fabric is None or fabric.global_rank == 0:
        _save_mask(query, args)
    pose = est.estimate(state, query)
    if fabric is not None:
        fabric.barrier()
        if fabric.global_rank > 0:
            return 0  # only rank 0 prints
    if args.json:
        out = {"reference": state.reference.name, "query": query.name, **pose.to_dict(trace=args.trace)}
        print(json.dumps(out, indent=1))
    else:
        rot = "\n".join("  [" + ", ".join(f"{v:+.6f}" for v in row) + "]" for row in pose.rotation.tolist())
        print(f"query elevation {pose.elevation:8.2f}°")
        print(f"query azimuth   {pose.azimuth:8.2f}°  (relative to the reference, counter-clockwise seen from above)")
        print(f"reference elevation {pose.reference_elevation:.2f}°")
        print("rotation, reference camera -> query camera (OpenCV):")
        print(rot)
        score = "score not computed (score_at_pose=false)" if math.isnan(pose.score) else f"score {pose.score:.6g}"
        print(f"{score}, {pose.rows} denoiser rows, {len(pose.trace)} candidates, {pose.seconds:.1f} s")
    return 0


def _one_line(exc: BaseException) -> str:
    """An exception's message on one line (an ``OSError`` with its file name, as the system gives it)."""
    text = " ".join(str(exc).split())
    return text or type(exc).__name__


def _one_line_warning(message: Any, category: type, filename: str, lineno: int, file: Any = None, line: Any = None) -> None:
    """``warnings.showwarning`` of the command: ``gen2sm: warning: MESSAGE`` on one line of standard error (no source line)."""
    print(f"gen2sm: warning: {' '.join(str(message).split())}", file=sys.stderr if file is None else file)


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``gen2sm`` command; returns the exit status."""
    # gen2sm never downloads weights: fail at once on a hub id (set HF_HUB_OFFLINE=0 to allow the hub).
    os.environ.setdefault("HF_HUB_OFFLINE", "1")
    try:
        with warnings.catch_warnings():
            warnings.showwarning = _one_line_warning
            return _run(argv)
    except (ValueError, OSError) as exc:  # bad input; a file the system refused (permissions, a full disk)
        print(f"gen2sm: error: {_one_line(exc)}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("gen2sm: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
