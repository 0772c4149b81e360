r"""``gen2sm eval DATASET``: evaluate an estimator on a posed dataset, resumably, on one or many devices.

DATASET is a dataset folder (E2VG's GSO or NAVI layout or gen2sm's folder format,
:mod:`gen2sm.data.datasets`), whose pairs are sampled as E2VG does, or a pairs file written by
``gen2sm pairs`` (JSON lines). The estimator is composed from ``--config`` and ``KEY=VALUE``
overrides exactly as for ``gen2sm estimate``.

**Results** go to one JSON-lines file (the format :mod:`gen2sm.eval.report` reads): a header
``{"kind": "header", "version", "name", "dataset", "config", "settings", "model", "licenses"}`` — the composed
configuration (interpolations unresolved), the evaluation settings, the model identity and the
licences of the models used (:meth:`gen2sm.Gen2SM.licenses`: the scoring backbone's and the generator's) — then one
``{"kind": "pair", ...}`` line per pair with its rotation error (degrees), the viewpoint change δ, the
elevation errors where the ground truth is known, the image files and the estimate.

**Running on many devices** uses Lightning Fabric (``--accelerator``, ``--devices``, ``--num-nodes``,
``--strategy``; CPU processes talk over gloo). Pairs are sharded **by reference** — all pairs of a
(object, reference) go to one rank, round-robin in the dataset's order — so each reference's
intermediate views are generated once, on one rank. Every rank appends each finished pair to its own
shard ``OUT.parts/rank<R>.jsonl`` at once (append, flush, ``fsync``); at the end rank 0 merges the
shards and any earlier ``OUT`` into ``OUT`` (atomically: a temporary file renamed over it), in the
dataset's pair order, and removes the shards.

**Resuming**: a rerun with the same command reads ``OUT`` and the shards, skips every pair already
there (a pair is its object, reference index and query index), and never writes one twice — after a
crash, Ctrl-C or SIGKILL at most the pair in flight is lost and redone (its unfinished last line is
left out, as :mod:`gen2sm.eval.results` reads every results file, and cut before appending). A rerun
whose configuration or settings differ from the header of an existing ``OUT`` (or shard) is refused:
its results would mix two estimators.

**The paper's protocol** (``--protocol paper``, :mod:`gen2sm.eval.protocol`): no ground-truth
elevation reaches the estimator, One-2-3-45 estimates them at the official settings (its overrides
come before the user's), the query is loaded with the reference's intrinsics; the header records it
(``settings["protocol"]`` and ``protocol``), so a resume with another protocol, or none, is refused.
Without ``--protocol`` the settings are gen2sm's default evaluation's (:mod:`gen2sm.eval.protocol`).

**Baselines** (``--method NAME``, an ``initializer`` option such as ``essential`` or ``vggt``): the
initializer runs alone as the estimator over the same pairs and writes the same rows
(:class:`gen2sm.eval.baseline.InitializerEstimator`), with no diffusion backbone built; a pair it
refuses (the geometry not determined) is written with ``"refused"`` (the reason) and
:data:`REFUSED_ERROR`, a miss, never skipped. The header records ``settings["method"]``.

Each pair row records both readings of the viewpoint change: ``viewpoint_change`` (the angle of the
relative rotation) and ``viewpoint_change_camera`` (the angle between the optical axes).

**The oracle** (``backbone=oracle``, test-only) renders a known mesh: when its ``backbone.mesh`` is
left unset, each object's mesh is taken from the dataset (the folder format's ``"object"``, which
:func:`gen2sm.data.folder.render_folder_dataset` writes). The true viewpoints it conditions on come
from the dataset's poses where the frame is z-up (:func:`gen2sm.data.datasets.load_pair_view`), so the
images need not carry gen2sm's PNG metadata.
"""

from __future__ import annotations

import dataclasses
import json
import os
import statistics
from collections import OrderedDict
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from gen2sm.data.pose_pairs import PosePair
from gen2sm.eval.results import read_result_lines

__all__ = ["REFUSED_ERROR", "RESULTS_VERSION", "launch_fabric", "pair_key", "read_pairs", "results_header", "run_eval"]

RESULTS_VERSION = 1


#: the rotation error written for a pair whose estimator refused it (no pose): the largest possible, a
#: miss at every threshold, so a refusal is never skipped
REFUSED_ERROR = 180.0


def pair_key(row: dict[str, Any] | PosePair) -> tuple[str, int, int]:
    """The identity of a pair in results: ``(object, reference_index, query_index)``."""
    if isinstance(row, PosePair):
        return (row.object, int(row.reference_index), int(row.query_index))
    return (str(row["object"]), int(row["reference_index"]), int(row["query_index"]))


def read_pairs(dataset: str | os.PathLike, kind: str = "auto", max_pairs: int = 20, seed: int = 0,
               include_self: bool = True) -> list[PosePair]:
    """The pairs of a dataset folder (sampled as E2VG does) or of a ``gen2sm pairs`` file.

    Raises:
        ValueError: a missing dataset, a pairs file with a bad line, or no pair at all.
    """
    from gen2sm.data.datasets import dataset_pairs, pair_from_dict

    path = Path(dataset)
    if path.is_file():
        pairs = []
        for n, line in enumerate(path.read_text().splitlines(), 1):
            if not line.strip():
                continue
            try:
                pairs.append(pair_from_dict(json.loads(line)))
            except (json.JSONDecodeError, KeyError, TypeError, ValueError) as exc:
                raise ValueError(f"{path}:{n}: not a pair line of 'gen2sm pairs' ({exc})") from exc
    else:
        pairs = dataset_pairs(path, kind, max_pairs, seed, include_self=include_self)
    if not pairs:
        raise ValueError(f"{path}: no pair to evaluate")
    keys = [pair_key(p) for p in pairs]
    if len(set(keys)) != len(keys):
        raise ValueError(f"{path}: a pair appears twice (object, reference index, query index)")
    return pairs


def results_header(cfg: Any, settings: dict[str, Any], dataset: str, name: str, model: dict[str, Any]) -> dict[str, Any]:
    """The header line of a results file (module docstring)."""
    from omegaconf import OmegaConf

    return {"kind": "header", "version": RESULTS_VERSION, "name": name, "dataset": dataset,
            "config": OmegaConf.to_container(cfg, resolve=False), "settings": settings, "model": model}


def _read_lines(path: Path) -> tuple[dict[str, Any] | None, list[dict[str, Any]]]:
    """Header and pair lines of a results file or shard, if it exists (an unfinished last line is left out)."""
    header, rows = None, []
    if not path.is_file():
        return header, rows
    for _, row in read_result_lines(path).rows:
        if row.get("kind") == "header":
            header = row
        elif row.get("kind") == "pair":
            rows.append(row)
    return header, rows


def _check_same(existing: dict[str, Any] | None, header: dict[str, Any], where: Path) -> None:
    if existing is None:
        return
    for key in ("config", "settings"):
        if existing.get(key) != header[key]:
            old, new = existing.get(key) or {}, header[key]
            diff = sorted(k for k in set(old) | set(new) if old.get(k) != new.get(k)) if isinstance(old, dict) else [key]
            raise ValueError(
                f"{where} holds results of another {key} (differs in: {', '.join(map(str, diff[:6]))}); resuming would mix "
                "two estimators: pass another --out, or the same configuration and settings as before"
            )


def _drop_torn_tail(path: Path) -> None:
    """Make a last line left without its newline by a kill mid-write safe to append after: cut it if it is
    unfinished (not JSON), or finish it with its newline if the kill came just before that (it is a
    complete pair, which the resume counted as done)."""
    if not path.is_file():
        return
    data = path.read_bytes()
    if data and not data.endswith(b"\n"):
        tail = data[data.rfind(b"\n") + 1:]
        try:
            json.loads(tail)
        except ValueError:
            with path.open("r+b") as f:
                f.truncate(data.rfind(b"\n") + 1)
            return
        with path.open("ab") as f:
            f.write(b"\n")


def _append(handle: Any, row: dict[str, Any]) -> None:
    handle.write(json.dumps(row) + "\n")
    handle.flush()
    os.fsync(handle.fileno())


def _pair_row(pair: PosePair, ref_view: Any, query_view: Any, pose: Any, rank: int) -> dict[str, Any]:
    from gen2sm import geometry

    refused = getattr(pose, "refused", None)
    # a refused pair has no pose: the largest error, a miss at every threshold (never skipped)
    error = REFUSED_ERROR if refused is not None else float(geometry.rotation_error(pose.rotation, np.asarray(pair.rotation)))
    row: dict[str, Any] = {
        "kind": "pair", "object": pair.object, "reference_index": pair.reference_index, "query_index": pair.query_index,
        "reference": str(pair.reference), "query": str(pair.query), "viewpoint_change": pair.viewpoint_change,
        "viewpoint_change_camera": pair.camera_direction_change,
        "rotation_error": error, "elevation_error": None, "reference_elevation_error": None,
        "estimate": pose.to_dict(), "rank": rank,
    }
    if refused is not None:
        row["refused"] = refused
        return row
    q_truth = (query_view.meta.get("looked_at_viewpoint") or {}).get("elevation") if pair.query_elevation is not None else None
    r_truth = (ref_view.meta.get("looked_at_viewpoint") or {}).get("elevation") if pair.reference_elevation is not None else None
    if q_truth is not None:
        row["elevation_error"] = float(pose.elevation - q_truth)
    if r_truth is not None:
        row["reference_elevation_error"] = float(pose.reference_elevation - r_truth)
        initial = pose.initial_elevation
        row["initial_elevation_error"] = None if initial is None or q_truth is None else float(initial - q_truth)
    return row


def _needs_mesh(cfg: Any) -> bool:
    from omegaconf import OmegaConf

    node = cfg.get("backbone")
    return node is not None and "mesh" in node.keys() and OmegaConf.is_missing(node, "mesh")


def run_eval(
    dataset: str | os.PathLike,
    out: str | os.PathLike,
    config: str | os.PathLike = "paper",
    overrides: Sequence[str] = (),
    *,
    kind: str = "auto",
    max_pairs: int = 20,
    seed: int = 0,
    include_self: bool = True,
    known_elevations: bool = True,
    limit: int | None = None,
    name: str | None = None,
    accelerator: str = "cpu",
    devices: int | str = 1,
    num_nodes: int = 1,
    strategy: str = "auto",
    progress: bool = True,
    protocol: str | None = None,
    loftr_weights: str | os.PathLike | None = None,
    method: str | None = None,
) -> Path:
    """Evaluate on a dataset and write (or complete) the results file ``out`` (module docstring).

    Args:
        dataset: a dataset folder or a ``gen2sm pairs`` file.
        out: the results file (``.jsonl``).
        config, overrides: the estimator, as for :meth:`gen2sm.Gen2SM.from_config`.
        kind, max_pairs, seed, include_self: the pair sampling of a dataset folder (E2VG: 20, 0, kept).
        known_elevations: give the views their ground-truth elevations where the dataset knows them;
            ``False``: nobody knows any elevation (use ``elevation=one2345`` then).
        limit: evaluate only the first ``limit`` pairs (a quick look; part of the settings).
        name: the row name in reports (default: ``out``'s stem).
        accelerator, devices, num_nodes, strategy: Lightning Fabric's.
        progress: a progress bar with the running accuracy.
        protocol: ``None`` (gen2sm's evaluation, as described by the arguments above) or
            ``"paper"``: the authors' protocol (:mod:`gen2sm.eval.protocol`): no ground-truth
            elevation reaches the estimator (``known_elevations`` is then ignored), One-2-3-45 at the
            official settings estimates them, the query gets the reference's intrinsics; its
            overrides come before ``overrides`` (which win). Recorded in the header
            (``settings["protocol"]`` and ``protocol``) and checked on resume.
        loftr_weights: with ``protocol``, a LoFTR weights file for the elevation matcher (else SIFT).
        method: ``None`` (the configured :class:`gen2sm.Gen2SM`) or an ``initializer`` config option
            (``"essential"``, ``"vggt"``, ...) run alone as the estimator
            (:class:`gen2sm.eval.baseline.InitializerEstimator`): no diffusion backbone is built, the
            option's settings come from ``initializer.*`` overrides; a refused pair is written with
            its ``refused`` reason and the error :data:`REFUSED_ERROR` (a miss). Recorded in the header.

    Returns:
        ``out``.

    Raises:
        ValueError: a bad dataset or configuration, or an existing ``out`` made with other settings.
    """
    out = Path(out)
    if out.suffix != ".jsonl":
        raise ValueError(f"the results file must end in .jsonl, got {out}")
    run = _plan(dataset, out, config, overrides, kind=kind, max_pairs=max_pairs, seed=seed, include_self=include_self,
                known_elevations=known_elevations, limit=limit, name=name, protocol=protocol, loftr_weights=loftr_weights,
                method=method)
    known_elevations = run.known_elevations
    fabric = launch_fabric(accelerator, devices, num_nodes, strategy)
    rank, world = fabric.global_rank, fabric.world_size
    todo = _todo(run, rank, world)
    run.parts.mkdir(parents=True, exist_ok=True)
    shard = run.parts / f"rank{rank}.jsonl"
    _drop_torn_tail(shard)
    _evaluate(run, todo, shard, known_elevations, rank, world, progress)
    fabric.barrier()
    if rank == 0:
        _merge(out, run.parts, run.pairs, run.header)
    fabric.barrier()
    return out


@dataclasses.dataclass
class _Run:
    """What every rank of one evaluation shares: its pairs, estimator configuration and header."""

    out: Path
    parts: Path  # the folder of the ranks' shards
    pairs: list[PosePair]
    config: str | os.PathLike
    overrides: list[str]
    cfg: Any  # the composed configuration
    per_object: bool  # the oracle's mesh comes from each pair's object
    header: dict[str, Any]  # the header line, without the model identity
    known_elevations: bool = True  # the views get their ground-truth elevations
    intrinsics: str = "own"  # "reference": the query is loaded with the reference's K (the paper protocol)
    method: str | None = None  # an initializer run alone (``--method``), else None: the configured Gen2SM


def _plan(dataset: str | os.PathLike, out: Path, config: str | os.PathLike, overrides: Sequence[str], *, kind: str,
          max_pairs: int, seed: int, include_self: bool, known_elevations: bool, limit: int | None, name: str | None,
          protocol: str | None = None, loftr_weights: str | os.PathLike | None = None, method: str | None = None) -> _Run:
    """Read the pairs, compose the estimator's configuration and check it against earlier results of ``out``."""
    from gen2sm.config import available, compose

    if method is not None:
        methods = [m for m in available("initializer") if m != "none"]
        if method not in methods:
            raise ValueError(f"--method must be an initializer run alone, one of {', '.join(methods)}; got {method!r} "
                             "(without --method the configured Gen2SM is evaluated)")
        if protocol is not None:
            raise ValueError("--method runs an initializer alone; --protocol is for the Gen2SM estimator (drop one of them)")

    chosen = None
    if protocol is not None:
        from gen2sm.eval.protocol import get_protocol

        chosen = get_protocol(protocol, dataset, kind, loftr_weights)
        known_elevations = chosen.known_elevations
    elif loftr_weights is not None:
        raise ValueError("loftr_weights is for a protocol (--protocol paper); otherwise set elevation.matcher=loftr "
                         "elevation.matcher_weights=FILE")
    pairs = read_pairs(dataset, kind, max_pairs, seed, include_self)
    if limit is not None:
        if int(limit) < 1:
            raise ValueError(f"limit must be >= 1, got {limit}")
        pairs = pairs[: int(limit)]
    overrides = [str(o) for o in overrides]
    composed = [*(chosen.overrides if chosen else ()), *overrides]  # what every rank composes its estimator from
    if method is not None:
        composed = [f"initializer={method}", *composed]
    cfg = compose(config, composed)
    per_object = method is None and _needs_mesh(cfg)
    if per_object and any(p.source is None for p in pairs):
        raise ValueError("backbone.mesh is unset and the dataset does not name each object's mesh (\"object\" in poses.json); "
                         "set backbone.mesh=... or evaluate a dataset written by render_folder_dataset")
    settings = {"config_name": str(config), "overrides": overrides, "kind": kind, "max_pairs": int(max_pairs), "seed": int(seed),
                "include_self": bool(include_self), "known_elevations": bool(known_elevations), "limit": limit}
    if chosen is not None:  # only then: the settings of results made without a protocol stay as they were
        settings["protocol"] = chosen.name
    if method is not None:  # likewise
        settings["method"] = method
    parts = out.parent / (out.name + ".parts")
    header = results_header(cfg, settings, str(Path(dataset).resolve()), name or out.stem, {})
    if chosen is not None:
        header["protocol"] = chosen.to_dict()
    for existing in (out, *_shards(parts)):
        _check_same(_read_lines(existing)[0], header, existing)
    return _Run(out, parts, pairs, config, composed, cfg, per_object, header, bool(known_elevations),
                chosen.intrinsics if chosen else "own", method)


def _shards(parts: Path) -> list[Path]:
    """The ranks' shards of a results file, in rank order."""
    return sorted(parts.glob("rank*.jsonl")) if parts.is_dir() else []


def launch_fabric(accelerator: str, devices: int | str, num_nodes: int, strategy: str) -> Any:
    """A launched Lightning Fabric, its CPU threads shared among the local processes or its GPU chosen.

    Args:
        accelerator: Lightning's accelerator name (``cpu``, ``gpu``, ``auto``).
        devices: processes (CPU) or devices per node, or ``"auto"``.
        num_nodes: nodes.
        strategy: Lightning's strategy (``auto``, ``ddp``, ...).

    Returns:
        The launched ``lightning.fabric.Fabric`` (every rank runs the caller's code from the start).
    """
    import torch
    from lightning.fabric import Fabric

    fabric = Fabric(accelerator=accelerator, devices=devices, num_nodes=num_nodes, strategy=strategy)
    fabric.launch()
    if accelerator == "cpu" and fabric.world_size > 1:
        torch.set_num_threads(max(1, (os.cpu_count() or 1) // fabric.world_size))
    elif torch.cuda.is_available() and accelerator in ("gpu", "cuda", "auto"):
        torch.cuda.set_device(fabric.local_rank)
    return fabric


def _todo(run: _Run, rank: int, world: int) -> list[list[PosePair]]:
    """This rank's unfinished pairs, grouped by (object, reference): every ``world``-th group from the ``rank``-th."""
    done = {pair_key(r) for path in (run.out, *_shards(run.parts)) for r in _read_lines(path)[1]}
    groups: OrderedDict[tuple[str, int], list[PosePair]] = OrderedDict()
    for p in run.pairs:
        groups.setdefault((p.object, p.reference_index), []).append(p)
    mine = [g for i, g in enumerate(groups.values()) if i % world == rank]
    todo = [[p for p in g if pair_key(p) not in done] for g in mine]
    return [g for g in todo if g]


def _estimators(run: _Run) -> Callable[[str | None], Any]:
    """The estimator of an object's pairs (one per object for the oracle without a mesh, else one), one in memory at a time."""
    from gen2sm.estimator import Gen2SM

    cache: dict[str | None, Any] = {}

    def estimator(source: str | None) -> Any:
        if run.method is not None:  # the initializer alone: no backbone
            if None not in cache:
                from gen2sm.config import instantiate_node
                from gen2sm.eval.baseline import InitializerEstimator
                from gen2sm.initializers import Initializer

                cache[None] = InitializerEstimator(instantiate_node(run.cfg, "initializer", Initializer), run.cfg)
            return cache[None]
        key = source if run.per_object else None
        if key not in cache:
            cache.clear()  # one backbone in memory at a time
            extra = [f"backbone.mesh={source}"] if run.per_object else []
            cache[key] = Gen2SM.from_config(run.config, [*run.overrides, *extra, "progress=false"])
        return cache[key]

    return estimator


def _evaluate(run: _Run, todo: list[list[PosePair]], shard: Path, known_elevations: bool, rank: int, world: int,
              progress: bool) -> None:
    """Estimate every pair of ``todo``, appending each row to ``shard`` as soon as it is done (a header first)."""
    from tqdm.auto import tqdm

    from gen2sm.data.datasets import load_pair_view

    estimator = _estimators(run)
    errors: list[float] = []
    bar = tqdm(total=sum(len(g) for g in todo), desc=f"eval{'' if world == 1 else f' rank {rank}'}", position=rank,
               disable=not progress, dynamic_ncols=True)
    with shard.open("a") as handle:
        if shard.stat().st_size == 0 or _read_lines(shard)[0] is None:
            _append(handle, {**run.header, "model": _model_identity(run, todo, estimator),
                             "licenses": estimator(todo[0][0].source).licenses() if todo else {}})
        for group in todo:
            est = estimator(group[0].source)
            masker = getattr(est, "masker", None)  # the configured automatic masker (an initializer alone has none: GrabCut)
            ref_view = load_pair_view(group[0], "reference", known_elevations, masker=masker)  # the same image for the whole group
            state = est.prepare_reference(ref_view)
            for pair in group:
                query_view = load_pair_view(pair, "query", known_elevations, intrinsics=run.intrinsics, masker=masker)
                pose = est.estimate(state, query_view)
                row = _pair_row(pair, ref_view, query_view, pose, rank)
                _append(handle, row)
                errors.append(row["rotation_error"])
                bar.update(1)
                bar.set_postfix(acc30=f"{np.mean(np.asarray(errors) <= 30):.0%}", median=f"{statistics.median(errors):.1f}°")
    bar.close()


def _model_identity(run: _Run, todo: list[list[PosePair]], estimator: Callable[[str | None], Any]) -> dict[str, Any]:
    """The header's ``model``: the backbone's identity, or the oracle's target and "per object" (none when nothing is left)."""
    if run.method is not None:
        return estimator(None).identity()
    if run.per_object:
        return {"backbone": str(run.cfg.backbone.get("_target_")), "mesh": "per object, from the dataset"}
    return estimator(todo[0][0].source).backbone.identity() if todo else {}


def _merge(out: Path, parts: Path, pairs: list[PosePair], header0: dict[str, Any]) -> None:
    """Write ``out`` from itself and the shards (pair order, each pair once), then remove the shards."""
    header, rows = _read_lines(out)
    found: dict[tuple, dict[str, Any]] = {pair_key(r): r for r in rows}
    shards = _shards(parts)
    for s in shards:
        h, rs = _read_lines(s)
        header = header or h
        for r in rs:
            found.setdefault(pair_key(r), r)
    order = {pair_key(p): i for i, p in enumerate(pairs)}
    ordered = sorted(found.values(), key=lambda r: order.get(pair_key(r), len(order)))
    tmp = out.with_name(out.name + ".tmp")
    with tmp.open("w") as f:
        f.write(json.dumps(header or header0) + "\n")
        for r in ordered:
            f.write(json.dumps(r) + "\n")
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, out)
    for s in shards:
        s.unlink()
    try:
        parts.rmdir()
    except OSError:
        pass
