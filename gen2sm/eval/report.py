r"""``gen2sm report RESULTS.jsonl [MORE.jsonl ...]``: the paper's tables and plots from evaluation results.

A results file has JSON lines: an optional header ``{"kind": "header", "name": ..., "config": ...,
"model": ...}`` and one ``{"kind": "pair", ...}`` line per evaluated pair with at least ``object``
and ``rotation_error`` (degrees), and where known ``viewpoint_change`` (δ, degrees),
``elevation_error``, ``reference`` and ``query`` (image files) and ``estimate``. A pair appearing
twice (same object, reference and query index) counts once, the last line winning. An unfinished
last line (a run killed mid-write) is skipped with a warning, as ``gen2sm eval`` skips it to resume
(:mod:`gen2sm.eval.results`).

:func:`write_report` writes, for one row per results file (named by the header's ``name``, else the
file's stem):

* ``table1.md`` / ``table1.csv`` — Table 1's layout: acc@15 and acc@30 per object then averaged over
  objects, with acc@5, acc@10, the median and the pair count (:func:`gen2sm.eval.metrics.pose_metrics`),
  the pairs refused (``"refused"`` rows: no pose, counted as misses), and the mean denoiser rows and
  seconds per pair (the estimate's ``rows`` and ``seconds``; "–" where the rows do not record them);
* ``table2.md`` / ``table2.csv`` — Table 2's layout: acc@15/acc@30 over all pairs and on δ ≥ 120° and
  δ ≥ 150°, where δ is the angle of the relative rotation (``delta="rotation"``, the default, the
  pairs' ``viewpoint_change``) or the angle between the two cameras' optical axes
  (``delta="camera"``, ``viewpoint_change_camera``, :attr:`gen2sm.data.pose_pairs.PosePair.camera_direction_change`);
  the paper does not define δ, so every table names the definition it used;
* with ``paper_rows``, ``paper_tables.md`` — Tables 1 and 2 in the paper's layout (NAVI and GSO
  columns), the published rows (:mod:`gen2sm.eval.published`, labelled "published") above each run's
  row, which sits in the column of its dataset (the kind its header records);
* ``error_cdf.png`` (the fraction of pairs under each error), ``accuracy_vs_change.png`` (acc@30 per
  δ bin), ``per_object.png`` (acc@30 per object) and ``worst_pairs.png`` (a contact sheet of the
  worst pairs of the first file: reference, query, error), which is skipped when the images are not
  on this machine.
"""

from __future__ import annotations

import csv
import json
import warnings
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from gen2sm.eval.metrics import pose_metrics
from gen2sm.eval.results import read_result_lines

__all__ = ["DELTAS", "read_results", "write_report", "paper_tables", "dataset_kind"]


def read_results(path: str | Path) -> tuple[dict[str, Any], list[dict[str, Any]]]:
    """``(header, pairs)`` of a results file (module docstring); duplicates keep their last line.

    The file is read as ``gen2sm eval`` reads it to resume (:func:`gen2sm.eval.results.read_result_lines`):
    an unfinished last line, cut by a crash, is left out with a warning.

    Raises:
        ValueError: a missing file, a line that is not a JSON object (other than an unfinished last
            one), a pair without ``object`` or ``rotation_error``, or a file with no pair.
    """
    p = Path(path)
    found = read_result_lines(p)
    if found.unfinished is not None:
        warnings.warn(f"{p}:{found.unfinished}: skipped an unfinished last line (a run cut mid-write); "
                      "rerun the same gen2sm eval command to complete the file", stacklevel=2)
    header: dict[str, Any] = {}
    pairs: dict[tuple, dict[str, Any]] = {}
    for n, row in found.rows:
        if row.get("kind") == "header":
            header = row
            continue
        if "object" not in row or "rotation_error" not in row:
            raise ValueError(f"{p}:{n}: a pair line needs \"object\" and \"rotation_error\"")
        key = (row["object"], row.get("reference_index"), row.get("query_index"), None if "reference_index" in row else n)
        pairs[key] = row
    if not pairs:
        raise ValueError(f"{p}: no evaluated pair")
    return header, list(pairs.values())


#: δ's definitions: --delta name -> (the pair field, the label tables use, what it is)
DELTAS = {
    "rotation": ("viewpoint_change", "δ_rot", "δ_rot: the angle of the relative rotation R_q R_rᵀ"),
    "camera": ("viewpoint_change_camera", "δ_cam", "δ_cam: the angle between the two cameras' optical axes"),
}


def _metrics(pairs: list[dict[str, Any]], delta: str = "rotation") -> dict[str, Any]:
    field = DELTAS[delta][0]
    changes = [r.get(field) for r in pairs]
    elev = [r.get("elevation_error") for r in pairs]
    m = pose_metrics([r["rotation_error"] for r in pairs], [r["object"] for r in pairs],
                     changes if all(c is not None for c in changes) else None,
                     elev if any(e is not None for e in elev) else None)
    # the cost per pair where the rows record it (the estimate's denoiser rows and seconds), and the refusals
    rows = [r["estimate"]["rows"] for r in pairs if isinstance(r.get("estimate"), dict) and r["estimate"].get("rows") is not None]
    secs = [r["estimate"]["seconds"] for r in pairs if isinstance(r.get("estimate"), dict) and r["estimate"].get("seconds") is not None]
    m["rows_per_pair"] = sum(rows) / len(rows) if rows else None
    m["seconds_per_pair"] = sum(secs) / len(secs) if secs else None
    m["refused"] = sum(1 for r in pairs if r.get("refused") is not None)
    return m


def _num(x: float | None, fmt: str) -> str:
    return "–" if x is None else format(x, fmt)


def _pct(x: float | None) -> str:
    return "–" if x is None else f"{100 * x:.1f}"


def _write_table(stem: Path, header: list[str], rows: list[list[str]], note: str | None = None) -> None:
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)] + ["| " + " | ".join(r) + " |" for r in rows]
    stem.with_suffix(".md").write_text("\n".join(lines) + "\n" + (f"\n{note}\n" if note else ""))
    with open(stem.with_suffix(".csv"), "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(header)
        w.writerows(rows)


def write_report(results: Sequence[str | Path], out: str | Path, delta: str = "rotation",
                 paper_rows: bool = False) -> dict[str, dict[str, Any]]:
    """Write the tables and plots of the module docstring to ``out``; returns each row's metrics.

    Args:
        results: results files (``gen2sm eval``'s JSON lines).
        out: the output folder.
        delta: δ's definition for Table 2 and the plot by viewpoint change: ``"rotation"`` or ``"camera"``.
        paper_rows: also write ``paper_tables.md`` with the paper's published rows.

    Raises:
        ValueError: a bad file (:func:`read_results`), an unknown ``delta``, or ``delta="camera"`` on
            results that do not record that angle (rerun ``gen2sm eval`` to record it).
    """
    if delta not in DELTAS:
        raise ValueError(f"delta must be one of {', '.join(DELTAS)}, got {delta!r}")
    field, label, meaning = DELTAS[delta]
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    runs: dict[str, tuple[dict, list[dict], dict]] = {}
    for path in results:
        header, pairs = read_results(path)
        if delta == "camera" and any(r.get(field) is None for r in pairs):
            raise ValueError(f"{path}: its pairs do not record {field} (results written before gen2sm recorded it); "
                             "rerun gen2sm eval on them, or report with --delta rotation")
        name = str(header.get("name") or Path(path).stem)
        while name in runs:
            name += "'"
        runs[name] = (header, pairs, _metrics(pairs, delta))
    t1 = [[name, str(m["objects"]), str(m["pairs"]), _pct(m["acc15"]), _pct(m["acc30"]), _pct(m["acc5"]), _pct(m["acc10"]),
           f"{m['median']:.1f}", str(m["refused"]), _num(m["rows_per_pair"], ".0f"), _num(m["seconds_per_pair"], ".2f")]
          for name, (_, _, m) in runs.items()]
    _write_table(out / "table1", ["method", "objects", "pairs", "acc@15 (%)", "acc@30 (%)", "acc@5 (%)", "acc@10 (%)", "median (°)",
                                  "refused", "rows/pair", "s/pair"], t1,
                 note="A refused pair (no pose: the geometry not determined) counts as a miss at every threshold.")
    t2 = []
    for name, (_, _, m) in runs.items():
        hard = m.get("change_at_least", {})
        cells = [name, _pct(m["acc15"]), _pct(m["acc30"])]
        for k in ("120", "150"):
            s = hard.get(k, {"pairs": 0, "acc15": None, "acc30": None})
            cells += [str(s["pairs"]), _pct(s["acc15"]), _pct(s["acc30"])]
        t2.append(cells)
    _write_table(out / "table2", ["method", "acc@15 (%)", "acc@30 (%)", f"pairs {label}≥120°", f"acc@15 {label}≥120° (%)",
                                  f"acc@30 {label}≥120° (%)", f"pairs {label}≥150°", f"acc@15 {label}≥150° (%)",
                                  f"acc@30 {label}≥150° (%)"], t2, note=f"{meaning} (the paper does not define δ).")
    if paper_rows:
        (out / "paper_tables.md").write_text(paper_tables(runs, label, meaning))
    _plots(out, runs, f"viewpoint change {label} (°)")
    (out / "metrics.json").write_text(json.dumps({k: {**v[2], "delta": delta} for k, v in runs.items()}, indent=1))
    return {k: v[2] for k, v in runs.items()}


def dataset_kind(header: dict[str, Any]) -> str | None:
    """``"gso"``, ``"navi"`` or ``None``: the dataset of a results file, as its header records it.

    The protocol's ``dataset_kind``, else the ``--kind`` of the settings, else the layout of the
    dataset folder if it is on this machine.
    """
    kind = (header.get("protocol") or {}).get("dataset_kind") or (header.get("settings") or {}).get("kind")
    if kind in ("gso", "navi"):
        return kind
    path = header.get("dataset")
    if path and Path(str(path)).is_dir():
        from gen2sm.data.datasets import detect_kind

        try:
            found = detect_kind(str(path))
        except ValueError:
            return None
        return found if found in ("gso", "navi") else None
    return None


def paper_tables(runs: dict[str, tuple[dict, list[dict], dict]], label: str = "δ_rot",
                 meaning: str = DELTAS["rotation"][2]) -> str:
    """Tables 1 and 2 in the paper's layout, the published rows first (labelled), then each run in its dataset's columns."""
    from gen2sm.eval.published import PAPER, TABLE1, TABLE2

    def f(x: float | None) -> str:
        return "–" if x is None else f"{x:.2f}"

    lines = [f"Table 1: rotation accuracy (%), per object then averaged. Published rows: {PAPER}.", "",
             "| method | source | NAVI acc@15 | NAVI acc@30 | GSO acc@15 | GSO acc@30 |", "|---|---|---|---|---|---|"]
    for method, row in TABLE1.items():
        lines.append(f"| {method} | published | {f(row['navi'][0])} | {f(row['navi'][1])} | {f(row['gso'][0])} | {f(row['gso'][1])} |")
    for name, (header, _, m) in runs.items():
        kind = dataset_kind(header)
        protocol = (header.get("settings") or {}).get("protocol") or "gen2sm default"
        cells = {k: (None, None) for k in ("navi", "gso")}
        if kind in cells:
            cells[kind] = (100 * m["acc15"], 100 * m["acc30"])
        where = f"this run ({protocol} protocol, {m['pairs']} pairs{'' if kind else ', dataset kind unknown'})"
        lines.append(f"| {name} | {where} | {f(cells['navi'][0])} | {f(cells['navi'][1])} | {f(cells['gso'][0])} | {f(cells['gso'][1])} |")
    if any(dataset_kind(h) is None for h, _, _ in runs.values()):
        lines += ["", "A run whose dataset is neither GSO nor NAVI (or unknown) has no column here: see table1.md."]
    lines += ["", f"Table 2: rotation accuracy (%) under large viewpoint changes on GSO. Published rows: {PAPER}. "
              f"Here {meaning}; the paper does not define δ.", "",
              f"| method | source | {label}≥120° acc@15 | {label}≥120° acc@30 | {label}≥150° acc@15 | {label}≥150° acc@30 |",
              "|---|---|---|---|---|---|"]
    for method, row in TABLE2.items():
        lines.append(f"| {method} | published | {f(row['120'][0])} | {f(row['120'][1])} | {f(row['150'][0])} | {f(row['150'][1])} |")
    for name, (header, _, m) in runs.items():
        kind = dataset_kind(header)
        hard = m.get("change_at_least", {})
        vals = []
        for k in ("120", "150"):
            s = hard.get(k) or {}
            vals += [None if s.get("acc15") is None else 100 * s["acc15"], None if s.get("acc30") is None else 100 * s["acc30"]]
        counts = "/".join(str((hard.get(k) or {}).get("pairs", 0)) for k in ("120", "150"))
        lines.append(f"| {name} | this run ({kind or 'unknown'} dataset, {counts} pairs) | " + " | ".join(f(v) for v in vals) + " |")
    return "\n".join(lines) + "\n"


def _plots(out: Path, runs: dict[str, tuple[dict, list[dict], dict]], change_label: str = "viewpoint change δ (°)") -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    fig, ax = plt.subplots(figsize=(5, 3.5))
    for name, (_, pairs, _) in runs.items():
        e = np.sort([r["rotation_error"] for r in pairs])
        ax.step(e, np.arange(1, len(e) + 1) / len(e), where="post", label=name)
    ax.set(xlabel="rotation error (°)", ylabel="fraction of pairs", xlim=(0, 180), ylim=(0, 1))
    for t in (15, 30):
        ax.axvline(t, color="0.8", lw=0.8)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(out / "error_cdf.png", dpi=110)
    plt.close(fig)

    fig, ax = plt.subplots(figsize=(5.5, 3.5))
    for name, (_, _, m) in runs.items():
        bins = [b for b in m.get("by_change", []) if b["pairs"]]
        if bins:
            ax.plot([(b["lo"] + b["hi"]) / 2 for b in bins], [100 * b["acc30"] for b in bins], "o-", label=name)
    ax.set(xlabel=change_label, ylabel="acc@30 (%)", xlim=(0, 180), ylim=(0, 100))
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(out / "accuracy_vs_change.png", dpi=110)
    plt.close(fig)

    objects = sorted({o for _, (_, _, m) in runs.items() for o in m["per_object"]})
    fig, ax = plt.subplots(figsize=(max(5.0, 0.35 * len(objects) * len(runs) + 2), 3.8))
    width = 0.8 / max(1, len(runs))
    for j, (name, (_, _, m)) in enumerate(runs.items()):
        vals = [100 * m["per_object"][o]["acc30"] if o in m["per_object"] else 0.0 for o in objects]
        ax.bar(np.arange(len(objects)) + j * width, vals, width, label=name)
    ax.set_xticks(np.arange(len(objects)) + 0.4 - width / 2, objects, rotation=60, ha="right", fontsize=7)
    ax.set(ylabel="acc@30 (%)", ylim=(0, 100))
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(out / "per_object.png", dpi=110)
    plt.close(fig)
    _worst(out, next(iter(runs.values()))[1])


def _worst(out: Path, pairs: list[dict], k: int = 6) -> None:
    import matplotlib.pyplot as plt
    from PIL import Image

    worst = sorted(pairs, key=lambda r: -r["rotation_error"])[:k]
    if not worst or not all(Path(str(r.get(s, ""))).is_file() for r in worst for s in ("reference", "query")):
        return  # the images are not on this machine: no contact sheet
    fig, axes = plt.subplots(len(worst), 2, figsize=(4.2, 2.1 * len(worst)), squeeze=False)
    for row, r in zip(axes, worst):
        for ax, side in zip(row, ("reference", "query")):
            ax.imshow(Image.open(r[side]).convert("RGB"))
            ax.set_xticks([])
            ax.set_yticks([])
        row[0].set_ylabel(f"{r['object']}", fontsize=7)
        est = r.get("estimate") or {}
        if r.get("refused") is not None:
            detail = " (refused: no pose)"
        elif est and est.get("elevation") is not None and est.get("azimuth") is not None:
            detail = f" → est. {est['elevation']:.0f}°/{est['azimuth']:.0f}°"
        else:
            detail = ""
        row[1].set_title(f"error {r['rotation_error']:.1f}°{detail}", fontsize=7)
    axes[0][0].set_title("reference", fontsize=8)
    fig.tight_layout()
    fig.savefig(out / "worst_pairs.png", dpi=100)
    plt.close(fig)
