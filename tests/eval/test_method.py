"""`gen2sm eval --method NAME`: an initializer alone as the estimator (a baseline), refusals as misses, no backbone."""

import json
from pathlib import Path

import pytest

from gen2sm.cli import main
from gen2sm.eval.report import read_results
from gen2sm.eval.runner import REFUSED_ERROR, pair_key, read_pairs, run_eval

#: a backbone that cannot be built: the baseline must never build it
NO_BACKBONE = ["backbone._target_=gen2sm.no_such_module.Backbone"]


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    pytest.importorskip("pyrender")
    from gen2sm.data.folder import render_folder_dataset

    root = tmp_path_factory.mktemp("method") / "data"
    # 64 px: few SIFT matches between different views (refusals), the same view twice has plenty (self-pairs)
    render_folder_dataset(["procedural:300301", "procedural:300302"], 3, root, seed=3, size=64)
    return root


def _lines(path):
    return [json.loads(line) for line in Path(path).read_text().splitlines() if line.strip()]


def test_essential_alone_writes_every_pair_with_refusals_as_misses(dataset, tmp_path):
    out = run_eval(dataset, tmp_path / "e.jsonl", "paper", NO_BACKBONE, method="essential", progress=False)
    rows = _lines(out)
    header, pairs = rows[0], rows[1:]
    assert header["settings"]["method"] == "essential" and header["model"]["initializer"]["name"] == "essential"
    assert header["licenses"] == {"initializer": "n/a (no weights: OpenCV SIFT, DIS optical flow and RANSAC)"}
    assert [pair_key(r) for r in pairs] == [pair_key(p) for p in read_pairs(dataset)]  # every pair, none skipped
    selfs = [r for r in pairs if r["reference_index"] == r["query_index"]]
    assert selfs and all(r.get("refused") is None and r["rotation_error"] < 0.5 for r in selfs)  # the homography's identity
    assert all(r["estimate"]["initializer"]["proposals"][0]["info"]["model"] == "homography" for r in selfs)
    refused = [r for r in pairs if r.get("refused")]
    assert refused, "64-px renders of different views should give some refusals"
    assert all(r["rotation_error"] == REFUSED_ERROR and "fewer than" in r["refused"] and r["estimate"]["rotation"] is None
               for r in refused)
    assert all(r["estimate"]["rows"] == 0 for r in pairs)
    # the report counts refusals as misses and shows rows and seconds per pair
    assert main(["report", str(out), "--out", str(tmp_path / "rep")]) == 0
    table = (tmp_path / "rep" / "table1.md").read_text().splitlines()
    cells = dict(zip([c.strip() for c in table[0].strip("|").split("|")], [c.strip() for c in table[2].strip("|").split("|")]))
    assert cells["refused"] == str(len(refused)) and cells["rows/pair"] == "0" and float(cells["s/pair"]) >= 0
    metrics = json.loads((tmp_path / "rep" / "metrics.json").read_text())["e"]
    assert metrics["refused"] == len(refused) and metrics["acc30"] <= 1 - len(refused) / len(pairs) + 1e-9
    _, read = read_results(out)
    assert len(read) == len(pairs)


def test_a_rerun_resumes_and_another_method_is_refused(dataset, tmp_path):
    out = tmp_path / "e.jsonl"
    run_eval(dataset, out, "paper", NO_BACKBONE, method="essential", limit=2, progress=False)
    run_eval(dataset, out, "paper", NO_BACKBONE, method="essential", limit=2, progress=False)
    assert len(_lines(out)) == 3
    with pytest.raises(ValueError):
        run_eval(dataset, out, "paper", NO_BACKBONE, limit=2, progress=False)  # Gen2SM on a baseline's results


def test_bad_methods_are_refused_with_the_choices(dataset, tmp_path):
    with pytest.raises(ValueError, match="one of essential, vggt"):
        run_eval(dataset, tmp_path / "x.jsonl", method="none", progress=False)
    with pytest.raises(ValueError, match="--protocol"):
        run_eval(dataset, tmp_path / "x.jsonl", method="essential", protocol="paper", progress=False)


def test_the_cli_runs_a_baseline(dataset, tmp_path, capsys):
    out = tmp_path / "c.jsonl"
    assert main(["eval", str(dataset), "--out", str(out), "--method", "essential", "--limit", "3", "--quiet", *NO_BACKBONE]) == 0
    assert len(_lines(out)) == 4 and "3 pairs" in capsys.readouterr().out
