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
