"""The benchmark scripts run (tiny sizes) and print their figures."""

import importlib.util
import json
import os

import numpy as np
import pytest

HERE = os.path.join(os.path.dirname(__file__), "..", "..", "benchmarks")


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
         "n_views=2", "generator.generation.steps=2"]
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


# The no-elevation modes of the benchmarks: nobody knows any elevation.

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


def test_upright_readings_grow_apart_off_centre(capsys):
    mod = load("upright_readings")
    gaps, offsets = mod.readings_gap(boxes=200, seed=1)
    assert gaps.min() >= 0.0 and gaps.max() < 45.0
    near, far = gaps[offsets < 0.25], gaps[offsets >= 0.5]
    assert near.size and far.size and float(sum(far) / far.size) > 2 * float(sum(near) / near.size)
    mod.main(["--boxes", "50"])
    assert "median" in capsys.readouterr().out


def test_view_sets_benchmark_runs(tmp_path, capsys):
    pytest.importorskip("pyrender")
    import json

    load("view_sets").main(["--objects", "1", "--queries", "1", "--strengths", "1", "--methods", "zero123plus_v1.2",
                            "one_side", "--resolution", "8", "--render-size", "64", "--one-side-samples", "2",
                            "--out", str(tmp_path)])
    data = json.loads((tmp_path / "results.json").read_text())
    assert set(data["runs"]) == {"1/zero123plus_v1.2", "1/one_side"} and data["meta"]["views"]["sv3d_orbit"] == 21
    table = (tmp_path / "table.md").read_text()
    assert "| 1 | zero123plus_v1.2 | 6 | 1 |" in table and "random azimuth" in table and "no change" in table
    assert "rows/query" in capsys.readouterr().out and (tmp_path / "layouts.png").is_file()


@pytest.mark.slow
def test_frontier_prints_rows_beside_baselines_resumes_and_joins_shards(tmp_path, capsys):
    pytest.importorskip("pyrender")
    frontier = load("frontier")
    args = ["--configs", "fast", "halving 1 basin", "--objects", "2", "--queries", "2", "--resolution", "8", "--render-size", "32",
            "--threads", "1", "n_views=8"]
    for k in (0, 1):  # two shards of the objects into one folder, as two processes would
        frontier.main([*args, "--shard", f"{k}/2", "--out", str(tmp_path)])
    out = capsys.readouterr().out
    table = (tmp_path / "table.md").read_text()
    assert "| fast | 4 |" in table and "| halving 1 basin | 4 |" in table  # both shards joined: 2 objects x 2 queries
    assert "| random azimuth | 4 |" in table and "| no change | 4 |" in table and "plot:" in out
    assert sorted(p.name for p in (tmp_path / "runs").iterdir()) == [
        "fast.0of2.json", "fast.1of2.json", "halving_1_basin.0of2.json", "halving_1_basin.1of2.json"]
    assert (tmp_path / "frontier.png").stat().st_size > 0
    # a rerun computes nothing and writes the same table
    frontier.main([*args, "--out", str(tmp_path)])
    assert "errors" not in capsys.readouterr().out and (tmp_path / "table.md").read_text() == table
    assert frontier.pareto([(1.0, 0.5), (2.0, 0.4), (3.0, 0.9), (0.5, 0.1)]) == [3, 0, 2]
    # --only-missed-by: nothing missed by more than 1000 degrees runs nothing; every pair is missed by more than -1
    frontier.main([*args, "--out", str(tmp_path), "--only-missed-by", "fast", "--miss-degrees", "1000", "--configs", "halving 1 basin"])
    assert "errors" not in capsys.readouterr().out
    frontier.main([*args, "--out", str(tmp_path), "--only-missed-by", "fast", "--miss-degrees", "-1", "--configs", "halving 1 basin"])
    assert "| halving 1 basin on fast misses | 4 |" in (tmp_path / "table.md").read_text()
    with pytest.raises(SystemExit, match="no saved pairs"):
        frontier.main([*args, "--out", str(tmp_path), "--only-missed-by", "paper"])


def test_missed_pairs_are_those_any_configuration_misses():
    from types import SimpleNamespace as NS

    frontier = load("frontier")
    pairs = [NS(i=i) for i in range(4)]
    runs = {"a": [NS(pair=pairs[0], rotation_error=20.0), NS(pair=pairs[1], rotation_error=3.0)],
            "b": [NS(pair=pairs[2], rotation_error=float("nan")), NS(pair=pairs[3], rotation_error=15.0)]}
    assert frontier.missed_pairs(runs, ["a", "b"], pairs, 15.0) == [pairs[0], pairs[2]]  # nan is a miss, 15 is not
    assert frontier.missed_pairs(runs, ["a"], pairs, 2.0) == [pairs[0], pairs[1]]


def test_masks_benchmark_prints_iou_beside_the_centred_box(capsys, tmp_path):
    pytest.importorskip("pyrender")
    out_file = tmp_path / "masks.json"
    summary = load("masks").main(["--objects", "2", "--size", "96", "--out", str(out_file)])
    out = capsys.readouterr().out
    assert "| noise | 2 |" in out and "centred box" in out and out_file.is_file()
    for kind in ("noise", "stripes", "photo"):
        s = summary[kind]
        assert s["images"] == 2 and 0.0 <= s["mean_iou"] <= 1.0 and 0.0 < s["box_mean_iou"] < 1.0
    assert summary["stripes"]["mean_iou"] > summary["stripes"]["box_mean_iou"]  # GrabCut beats no segmentation there
    # the best of GrabCut's candidates bounds its choice: never below the chosen mask (before the refusal checks)
    assert all(s["best_candidate_mean_iou"] >= s["mean_iou"] - 0.02 for s in summary.values()) and "best candidate" in out


def test_photos_benchmark_puts_masks_and_baselines_side_by_side_and_resumes(capsys, tmp_path):
    pytest.importorskip("pyrender")
    photos = load("photos")
    args = ["--objects", "1", "--queries", "2", "--size", "128", "--threads", "1", "--out", str(tmp_path), "n_views=2",
            "search.strategies.trust.iterations=1"]
    results = photos.main(args)
    out = capsys.readouterr().out
    for row in (*photos.ROWS, "random azimuth", "no change"):
        assert f"| {row} | 2 |" in out and results[row]["all"]["pairs"] == 2
    assert results["essential"]["all"]["rows"] == 0 and results["two-side, true mask"]["all"]["rows"] > 0
    assert all(results[r]["noise"]["pairs"] == 2 for r in photos.ROWS)  # the first object's background kind
    # each pair records its masks' IoU with the true ones: 1 for the true masks, the masker's for the auto ones
    assert results["two-side, true mask"]["all"]["mask_iou"] == 1.0 and 0.5 < results["two-side, auto mask"]["all"]["mask_iou"] <= 1.0
    assert results["random azimuth"]["all"].get("mask_iou") is results["no change"]["all"]["mask_iou"] is None and "| mask IoU |" in out
    # "no change" errs by the viewpoint change; a rerun computes nothing and gives the same table
    pairs = json.loads((tmp_path / "results.json").read_text())["pairs"]["essential"]
    assert results["no change"]["all"]["median"] == pytest.approx(float(np.median([p["viewpoint_change"] for p in pairs])))
    table = (tmp_path / "table.md").read_text()
    photos.main(args)
    assert "procedural:950000 (" not in capsys.readouterr().out and (tmp_path / "table.md").read_text() == table
    # the pairs are fixed by the seed: one query per band, in order
    made = photos.photo_pairs(["procedural:1"], 3, [0.0, 40.0, 90.0, 180.0], 0)
    assert [k for _, k in made] == ["noise"] * 3 and made == photos.photo_pairs(["procedural:1"], 3, [0.0, 40.0, 90.0, 180.0], 0)
    # the essential rows' matcher is recorded (default SIFT + flow) and can be chosen
    assert json.loads((tmp_path / "results.json").read_text())["meta"]["matcher"] == "sift+flow"
    photos.main(["--objects", "1", "--queries", "2", "--size", "128", "--threads", "1", "--out", str(tmp_path / "sift"),
                 "--rows", "essential", "--matcher", "sift", "n_views=2"])
    assert json.loads((tmp_path / "sift" / "results.json").read_text())["meta"]["matcher"] == "sift"


def test_unet_savings_pack_table(capsys):
    load("unet_savings").main(["--pack", "--size", "tiny", "--repeats", "1", "--views", "4"])
    rows = {line.split()[0]: line.split() for line in capsys.readouterr().out.splitlines() if line.startswith(("search ", "refine "))}
    assert rows["search"][1:3] == ["8", "2/1"] and rows["refine"][1:3] == ["4", "2/1"]  # rows, calls plain/packed
    assert all(float(r[-1]) < 1e-5 for r in rows.values())  # packed equals plain


def test_loss_probe_refuses_a_pair_outside_the_set():
    with pytest.raises(SystemExit) as exc:
        load("loss_probe").main(["--objects", "procedural:0", "--queries", "2", "--pair", "2"])
    assert exc.value.code == 2


def test_loss_probe_runs(capsys):
    pytest.importorskip("pyrender")
    out = load("loss_probe").main(
        ["--objects", "procedural:0", "--queries", "1", "--pair", "0", "--coarse", "--scan-roll", "0", "--scan-step", "90", "--",
         "n_views=4", "score=one_side", "roll=grid", "roll.range=[0,15]", "roll.iterations=1", "roll.extra_iterations=0",
         "roll.popsize=2", "roll.keep=1"])
    assert [c["deroll"] for c in out["coarse"]] == [0.0, 15.0]
    assert all(np.isfinite(out[k]["loss"]) and out[k]["loss"] >= 0 for k in ("estimate", "truth"))
    (scan,) = out["scan"].values()
    assert [a for a, _ in scan] == [0.0, 90.0, 180.0, 270.0]
    assert "loss along azimuth" in capsys.readouterr().out


def test_loss_probe_line_and_joint_starts(capsys):
    pytest.importorskip("pyrender")
    out = load("loss_probe").main(
        ["--objects", "procedural:0", "--queries", "1", "--pair", "0", "--line", "truth", "30,350,5", "--line-points", "5",
         "--joint-from", "20,10,0", "--", "n_views=4", "score=one_side", "roll=grid", "roll.range=[0,15]", "roll.iterations=1",
         "roll.extra_iterations=1", "roll.popsize=2", "roll.keep=1"])
    truth = out["truth"]
    assert [round(row[0], 2) for row in out["line"]] == [-0.5, 0.0, 0.5, 1.0, 1.5]
    at_truth = out["line"][1]  # s = 0 is the first point, the truth
    assert at_truth[1:4] == pytest.approx([truth["elevation"], truth["azimuth"], -truth["roll"]])
    assert at_truth[4] == pytest.approx(truth["loss"], rel=1e-6)
    assert out["line"][3][1:4] == pytest.approx([30.0, 350.0, 5.0])
    (joint,) = out["joint"]
    assert joint["start"] == [20.0, 10.0, 0.0] and np.isfinite(joint["loss"]) and len(joint["end"]) == 3
    assert "the joint CMA-ES from given starts" in capsys.readouterr().out
    with pytest.raises(SystemExit):
        load("loss_probe").main(["--objects", "procedural:0", "--queries", "1", "--pair", "0", "--line", "truth", "1,2"])


def test_roll_framing_compares_turned_mask_rules(capsys):
    pytest.importorskip("pyrender")
    from gen2sm import images

    before = images.ROLL_MASK_SIGMA
    out = load("roll_framing").main(["--objects", "procedural:0", "--queries", "2", "--seed", "3", "--sigmas", "0", "0.5",
                                     "--render-size", "64", "--resolution", "16", "--threads", "1"])
    assert images.ROLL_MASK_SIGMA == before  # the module's rule is restored
    assert len(out["pairs"]) == 2 and set(out["summary"]) == {0.0, 0.5}
    for s in out["summary"].values():
        assert 0 <= s["pairs_framed_alike"] <= 2 and s["bbox_pixels_off"] >= 0
        assert 0.0 <= s["median_mse"] <= s["max_mse"] and np.isfinite(s["mean_mse"])
    assert set(out["pairs"][0]["rules"][0.5]) == {"bbox_pixels_off", "mse"}
    assert "nearest pixels" in capsys.readouterr().out
    # unrolled queries are not turned at all: framed exactly alike, by either rule
    flat = load("roll_framing").main(["--objects", "procedural:0", "--queries", "2", "--seed", "3", "--sigmas", "0", "0.5",
                                      "--render-size", "64", "--resolution", "16", "--query-roll", "0", "0", "--threads", "1"])
    assert all(s["bbox_pixels_off"] == 0 and s["max_mse"] == 0.0 and s["pairs_framed_alike"] == 2 for s in flat["summary"].values())
    with pytest.raises(SystemExit):
        load("roll_framing").main(["--objects", "procedural:0", "--sigmas", "-1"])
