"""`gen2sm report`: the paper's tables from results files, duplicates, plots, bad input."""

import csv
import json

import numpy as np
import pytest
from PIL import Image

from gen2sm.cli import main
from gen2sm.eval.report import read_results, write_report


def _results(path, name, errors, objects, changes, images=None):
    lines = [json.dumps({"kind": "header", "name": name, "config": {"score": "two_side"}})]
    for i, (e, o, d) in enumerate(zip(errors, objects, changes)):
        row = {"kind": "pair", "object": o, "reference_index": 0, "query_index": i, "rotation_error": e, "viewpoint_change": d}
        if images:
            row.update(reference=str(images[0]), query=str(images[1]), estimate={"elevation": 10.0, "azimuth": 20.0})
        lines.append(json.dumps(row))
    path.write_text("\n".join(lines) + "\n")
    return path


def test_tables_average_over_objects_and_split_by_viewpoint_change(tmp_path, capsys):
    a = _results(tmp_path / "a.jsonl", "two-side", [1, 2, 3, 50, 20], ["x", "x", "x", "y", "y"], [10, 20, 130, 160, 125])
    b = _results(tmp_path / "b.jsonl", "one-side", [40, 40], ["x", "y"], [10, 10])
    assert main(["report", str(a), str(b), "--out", str(tmp_path / "rep")]) == 0
    assert "two-side" in capsys.readouterr().out
    rows = list(csv.reader(open(tmp_path / "rep" / "table1.csv")))
    assert rows[0][:5] == ["method", "objects", "pairs", "acc@15 (%)", "acc@30 (%)"]
    two = dict(zip(rows[0], rows[1]))
    # object x: 3/3 within 15 and 30; object y: 0/2 within 15, 1/2 within 30
    assert two["acc@15 (%)"] == "50.0" and two["acc@30 (%)"] == "75.0" and two["pairs"] == "5" and two["median (°)"] == "3.0"
    t2 = list(csv.reader(open(tmp_path / "rep" / "table2.csv")))
    hard = dict(zip(t2[0], t2[1]))
    # δ >= 120: x {3} -> 1; y {50, 20} -> 0.5 at 30°
    assert hard["pairs δ_rot≥120°"] == "3" and hard["acc@30 δ_rot≥120° (%)"] == "75.0" and hard["pairs δ_rot≥150°"] == "1"
    assert dict(zip(t2[0], t2[2]))["pairs δ_rot≥120°"] == "0" and dict(zip(t2[0], t2[2]))["acc@30 δ_rot≥120° (%)"] == "–"
    for f in ("table1.md", "table2.md", "error_cdf.png", "accuracy_vs_change.png", "per_object.png", "metrics.json"):
        assert (tmp_path / "rep" / f).is_file()
    assert not (tmp_path / "rep" / "worst_pairs.png").exists()  # no images on this machine


def test_duplicate_pairs_count_once_and_the_contact_sheet_is_drawn(tmp_path):
    img = tmp_path / "i.png"
    Image.fromarray(np.full((16, 16, 3), 128, np.uint8)).save(img)
    p = _results(tmp_path / "r.jsonl", "r", [10.0, 80.0], ["x", "x"], [30, 90], images=(img, img))
    with open(p, "a") as f:  # a resumed run wrote pair 1 again, with a different result
        f.write(json.dumps({"kind": "pair", "object": "x", "reference_index": 0, "query_index": 1, "rotation_error": 5.0,
                            "viewpoint_change": 90, "reference": str(img), "query": str(img)}) + "\n")
    header, pairs = read_results(p)
    assert header["name"] == "r" and sorted(r["rotation_error"] for r in pairs) == [5.0, 10.0]
    metrics = write_report([p], tmp_path / "rep")
    assert metrics["r"]["pairs"] == 2 and (tmp_path / "rep" / "worst_pairs.png").is_file()


def test_bad_results_are_named(tmp_path):
    with pytest.raises(ValueError, match="does not exist"):
        read_results(tmp_path / "none.jsonl")
    bad = tmp_path / "bad.jsonl"
    bad.write_text('{"kind": "pair", "object": "x"}\n')
    with pytest.raises(ValueError, match=r"bad.jsonl:1: a pair line needs"):
        read_results(bad)
    bad.write_text("not json\n")
    with pytest.raises(ValueError, match="not a JSON line"):
        read_results(bad)
    bad.write_text(json.dumps({"kind": "header"}) + "\n")
    with pytest.raises(ValueError, match="no evaluated pair"):
        read_results(bad)


def test_an_unfinished_last_line_is_skipped_with_a_warning_as_eval_skips_it(tmp_path, capsys):
    from gen2sm.eval.runner import _read_lines, pair_key

    p = _results(tmp_path / "r.jsonl", "r", [10.0, 80.0], ["x", "x"], [30, 90])
    full = json.dumps({"kind": "pair", "object": "x", "reference_index": 0, "query_index": 2, "rotation_error": 5.0})
    with open(p, "a") as f:
        f.write(full[: len(full) // 2])  # the process died while writing its third pair
    with pytest.warns(UserWarning, match=r"r.jsonl:4: skipped an unfinished last line"):
        header, pairs = read_results(p)
    eval_header, eval_pairs = _read_lines(p)  # what `gen2sm eval` resumes from
    assert header == eval_header and [pair_key(r) for r in pairs] == [pair_key(r) for r in eval_pairs] == [("x", 0, 0), ("x", 0, 1)]
    capsys.readouterr()
    assert main(["report", str(p), "--out", str(tmp_path / "rep")]) == 0  # the command prints the warning on one line
    printed = capsys.readouterr()
    assert "| r | 1 | 2 |" in printed.out
    assert printed.err.count("\n") == 1 and printed.err.startswith("gen2sm: warning: ") and "r.jsonl:4: skipped an" in printed.err


def test_a_bad_line_that_is_not_an_unfinished_last_one_is_refused(tmp_path):
    from gen2sm.eval.runner import _read_lines

    p = _results(tmp_path / "r.jsonl", "r", [10.0, 80.0], ["x", "x"], [30, 90])
    lines = p.read_text().splitlines()
    p.write_text("\n".join([lines[0], lines[1][:20], lines[2]]) + "\n")  # cut in the middle of the file
    for read in (read_results, _read_lines):
        with pytest.raises(ValueError, match=r"r.jsonl:2: not a JSON line"):
            read(p)
    p.write_text("\n".join(lines[:2]) + "\n" + lines[2][:20] + "\n")  # a bad last line that has its newline: not cut mid-write
    for read in (read_results, _read_lines):
        with pytest.raises(ValueError, match=r"r.jsonl:3: not a JSON line"):
            read(p)
    p.write_text("\n".join(lines[:2]) + "\n[1, 2]\n")
    with pytest.raises(ValueError, match=r"r.jsonl:3: not a JSON object"):
        read_results(p)
