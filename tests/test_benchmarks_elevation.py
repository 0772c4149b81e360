"""The no-elevation modes of the benchmarks: nobody knows any elevation."""

import importlib.util
import os

import pytest

HERE = os.path.join(os.path.dirname(__file__), "..", "benchmarks")


def load(name):
    spec = importlib.util.spec_from_file_location(name, os.path.join(HERE, f"{name}.py"))
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_run_pairs_without_a_reference_elevation_needs_an_estimator():
    from gen2sm import Gen2SM
    from gen2sm.data.pairs import synthetic_pairs
    from gen2sm.eval.synthetic import run_pairs

    pairs = synthetic_pairs(["procedural:0"], 1, seed=3)
    base = ["backbone=oracle", "backbone.mesh=procedural:0", "score=one_side", "search=grid", "progress=false"]
    with pytest.raises(ValueError, match="unknown"):
        run_pairs(pairs, lambda obj: Gen2SM.from_config("light", base), known_reference_elevation=False)
    res = run_pairs(pairs, lambda obj: Gen2SM.from_config("light", [*base, "elevation=one2345", "elevation.repeats=1"]),
                    known_reference_elevation=False)
    assert len(res) == 1 and res[0].rotation_error < 30.0


def test_elevation_benchmark_prints_its_figures(capsys, tmp_path):
    import json

    load("elevation_accuracy").main(["--objects", "procedural:1", "--views", "1", "--json", str(tmp_path / "e.json")])
    out = capsys.readouterr().out
    assert "1 images: one2345 median" in out and "constant 30°" in out
    assert json.loads((tmp_path / "e.json").read_text())["elevation"]["images"] == 1


@pytest.mark.slow
def test_accuracy_benchmark_no_elevations_mode(tmp_path, capsys):
    import json

    load("accuracy").main(["--tracks", "d", "--objects", "1", "--queries", "1", "--n-views", "2", "--samples", "1",
                           "--strengths", "0", "--methods", "one_side", "--no-elevations", "--out", str(tmp_path)])
    runs = json.loads((tmp_path / "results.json").read_text())
    assert runs["meta"]["args"]["no_elevations"] is True and set(runs["runs"]) == {"d0/one_side"}
