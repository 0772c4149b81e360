"""The benchmark scripts run (tiny sizes) and print their figures."""

import importlib.util
import os

import pytest

HERE = os.path.join(os.path.dirname(__file__), "..", "benchmarks")


def load(name):
    spec = importlib.util.spec_from_file_location(name, os.path.join(HERE, f"{name}.py"))
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_score_throughput(capsys):
    load("score_throughput").main(["--views", "2", "--samples", "1", "--chunks", "8", "--bivs", "1"])
    out = capsys.readouterr().out
    assert "rows/s" in out and "ratio best batched" in out


def test_gpu_timing_smoke(capsys):
    load("gpu_timing").main(
        ["--size", "tiny", "--device", "cpu", "--dtype", "float32", "--queries", "1", "--presets", "light", "--",
         "n_views=2", "refine_iterations=1", "score.generation.steps=2"]
    )
    out = capsys.readouterr().out
    assert "s/query" in out and "light" in out


@pytest.mark.slow
def test_oracle_accuracy_runs(capsys):
    pytest.importorskip("pyrender")
    load("oracle_accuracy").main(["--preset", "light", "--objects", "procedural:0", "--queries", "1", "--", "n_views=4", "backbone.lighting=flat"])
    assert "summary" in capsys.readouterr().out


@pytest.mark.slow
def test_accuracy_benchmark_runs_every_track_kind(tmp_path, capsys):
    pytest.importorskip("pyrender")
    import json

    load("accuracy").main(["--tracks", "a", "d", "--objects", "1", "--queries", "1", "--n-views", "2", "--samples", "1",
                           "--strengths", "1", "--out", str(tmp_path)])
    runs = json.loads((tmp_path / "results.json").read_text())["runs"]
    assert set(runs) == {f"{t}/{m}" for t in ("a", "d1") for m in ("two_side", "one_side", "generate_match")}
    rows = {k: v["summary"]["rows_per_query"] / v["pairs"][0]["rows"] for k, v in runs.items()}
    assert all(r == 1.0 for r in rows.values())
    # equal rows per candidate: two-side 2 N M = 4; one-side M = 4; generate-and-match 2 steps x 2
    per_candidate = {k.split("/")[1]: v["pairs"][0]["rows"] for k, v in runs.items() if k.startswith("a/")}
    assert per_candidate["two_side"] == per_candidate["one_side"] == per_candidate["generate_match"]
    assert "| a | two_side |" in (tmp_path / "table.md").read_text() and "p (vs chance)" in capsys.readouterr().out
    for v in runs.values():  # "no change" errs by the viewpoint change itself
        s, changes = v["summary"], [p["viewpoint_change"] for p in v["pairs"]]
        assert s["no_change_median"] == pytest.approx(sorted(changes)[len(changes) // 2])
        assert s["no_change_acc30"] == sum(c < 30 for c in changes) / len(changes)
