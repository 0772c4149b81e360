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
  objects, with acc@5, acc@10, the median and the pair count (:func:`gen2sm.eval.metrics.pose_metrics`);
* ``table2.md`` / ``table2.csv`` — Table 2's layout: acc@15/acc@30 over all pairs and on δ ≥ 120° and
  δ ≥ 150°;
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

__all__ = ["read_results", "write_report"]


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


def _metrics(pairs: list[dict[str, Any]]) -> dict[str, Any]:
    changes = [r.get("viewpoint_change") for r in pairs]
    elev = [r.get("elevation_error") for r in pairs]
    return pose_metrics([r["rotation_error"] for r in pairs], [r["object"] for r in pairs],
                        changes if all(c is not None for c in changes) else None,
                        elev if any(e is not None for e in elev) else None)


def _pct(x: float | None) -> str:
    return "–" if x is None else f"{100 * x:.1f}"


def _write_table(stem: Path, header: list[str], rows: list[list[str]]) -> None:
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)] + ["| " + " | ".join(r) + " |" for r in rows]
    stem.with_suffix(".md").write_text("\n".join(lines) + "\n")
    with open(stem.with_suffix(".csv"), "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(header)
        w.writerows(rows)


def write_report(results: Sequence[str | Path], out: str | Path) -> dict[str, dict[str, Any]]:
    """Write the tables and plots of the module docstring to ``out``; returns each row's metrics."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    runs: dict[str, tuple[dict, list[dict], dict]] = {}
    for path in results:
        header, pairs = read_results(path)
        name = str(header.get("name") or Path(path).stem)
        while name in runs:
            name += "'"
        runs[name] = (header, pairs, _metrics(pairs))
    t1 = [[name, str(m["objects"]), str(m["pairs"]), _pct(m["acc15"]), _pct(m["acc30"]), _pct(m["acc5"]), _pct(m["acc10"]),
           f"{m['median']:.1f}"] for name, (_, _, m) in runs.items()]
    _write_table(out / "table1", ["method", "objects", "pairs", "acc@15 (%)", "acc@30 (%)", "acc@5 (%)", "acc@10 (%)", "median (°)"], t1)
    t2 = []
    for name, (_, _, m) in runs.items():
        hard = m.get("change_at_least", {})
        cells = [name, _pct(m["acc15"]), _pct(m["acc30"])]
        for k in ("120", "150"):
            s = hard.get(k, {"pairs": 0, "acc15": None, "acc30": None})
            cells += [str(s["pairs"]), _pct(s["acc15"]), _pct(s["acc30"])]
        t2.append(cells)
    _write_table(out / "table2", ["method", "acc@15 (%)", "acc@30 (%)", "pairs δ≥120°", "acc@15 δ≥120° (%)", "acc@30 δ≥120° (%)",
                                  "pairs δ≥150°", "acc@15 δ≥150° (%)", "acc@30 δ≥150° (%)"], t2)
    _plots(out, runs)
    (out / "metrics.json").write_text(json.dumps({k: v[2] for k, v in runs.items()}, indent=1))
    return {k: v[2] for k, v in runs.items()}


def _plots(out: Path, runs: dict[str, tuple[dict, list[dict], dict]]) -> None:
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
    ax.set(xlabel="viewpoint change δ (°)", ylabel="acc@30 (%)", xlim=(0, 180), ylim=(0, 100))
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
        detail = f" → est. {est.get('elevation', float('nan')):.0f}°/{est.get('azimuth', float('nan')):.0f}°" if est else ""
        row[1].set_title(f"error {r['rotation_error']:.1f}°{detail}", fontsize=7)
    axes[0][0].set_title("reference", fontsize=8)
    fig.tight_layout()
    fig.savefig(out / "worst_pairs.png", dpi=100)
    plt.close(fig)
