"""`gen2sm eval`: resumable after SIGKILL, never a duplicate, config mismatch refused, 2-process DDP = 1 process."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from gen2sm.cli import main
from gen2sm.eval.report import read_results
from gen2sm.eval.runner import pair_key, read_pairs, run_eval

#: a cheap exact estimator: the oracle at 64 px, one-side, the official grid (about 1 s a pair)
FAST = ["backbone=oracle", "score=one_side", "search=grid", "backbone.render_size=64", "backbone.resolution=16"]


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    pytest.importorskip("pyrender")
    from gen2sm.data.folder import render_folder_dataset

    root = tmp_path_factory.mktemp("eval") / "data"
    render_folder_dataset(["procedural:300101", "procedural:300102", "procedural:300103"], 4, root, seed=1, size=64)
    return root


def _cli(*args):
    env = {**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parents[2])}
    return [sys.executable, "-m", "gen2sm.cli", *map(str, args)], env


def _lines(path):
    return [json.loads(line) for line in Path(path).read_text().splitlines() if line.strip()]


def test_eval_writes_a_header_and_one_line_per_pair(dataset, tmp_path):
    out = run_eval(dataset, tmp_path / "r.jsonl", "light", FAST, progress=False)
    rows = _lines(out)
    assert rows[0]["kind"] == "header" and rows[0]["config"]["score"]["_target_"].endswith("OneSideScore")
    assert rows[0]["settings"]["overrides"] == FAST and rows[0]["model"]["mesh"].startswith("per object")
    assert rows[0]["licenses"] == {"backbone": "n/a (renders a known mesh)"}  # one-side: no generator
    pairs = read_pairs(dataset)
    assert [pair_key(r) for r in rows[1:]] == [pair_key(p) for p in pairs]  # every pair once, in the dataset's order
    assert all(r["rotation_error"] < 5.0 for r in rows[1:])  # the oracle: exact up to the grid
    assert all(abs(r["elevation_error"]) < 1e-3 for r in rows[1:])  # known elevations: the grid keeps the truth
    assert not (tmp_path / "r.jsonl.parts").exists()
    # report reads it
    assert main(["report", str(out), "--out", str(tmp_path / "rep")]) == 0
    assert (tmp_path / "rep" / "table1.md").is_file()


def test_rerun_skips_finished_pairs_and_refuses_another_config(dataset, tmp_path):
    out = tmp_path / "r.jsonl"
    run_eval(dataset, out, "light", FAST, limit=3, progress=False)
    first = _lines(out)
    run_eval(dataset, out, "light", FAST, limit=3, progress=False)  # nothing left to do: unchanged
    assert _lines(out) == first
    with pytest.raises(ValueError, match="another config"):
        run_eval(dataset, out, "light", [*FAST, "score.n_samples=2"], limit=3, progress=False)
    with pytest.raises(ValueError, match="another settings"):
        run_eval(dataset, out, "light", FAST, limit=4, progress=False)


def test_the_oracle_reads_the_viewpoints_from_the_dataset_when_the_images_carry_none(dataset, tmp_path):
    import shutil

    from PIL import Image

    from gen2sm.images import read_image

    plain = tmp_path / "plain" / "procedural_300101"
    shutil.copytree(dataset / "procedural_300101", plain)
    for png in sorted((plain / "images").glob("*.png")):
        with Image.open(png) as img:
            pixels = np.asarray(img.convert("RGB"))
        Image.fromarray(pixels).save(png)  # the pixels alone: no gen2sm metadata chunk
        assert read_image(png)[2] == {}
    with_meta = _lines(run_eval(dataset / "procedural_300101", tmp_path / "meta.jsonl", "light", FAST, progress=False))[1:]
    without = _lines(run_eval(plain, tmp_path / "plain.jsonl", "light", FAST, progress=False))[1:]
    assert [pair_key(r) for r in without] == [pair_key(r) for r in with_meta] and len(without) == 4
    for a, b in zip(with_meta, without):  # poses.json alone gives the oracle what the PNG metadata gave it
        assert b["rotation_error"] < 5.0 and b["rotation_error"] == pytest.approx(a["rotation_error"], abs=1e-3)
        assert abs(b["elevation_error"]) < 1e-3


def test_sigkill_halfway_then_rerun_loses_and_duplicates_nothing(dataset, tmp_path):
    out = tmp_path / "k.jsonl"
    cmd, env = _cli("eval", dataset, "--out", out, "--config", "light", "--quiet", *FAST)
    shard = tmp_path / "k.jsonl.parts" / "rank0.jsonl"
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    total = len(read_pairs(dataset))
    deadline = time.time() + 300
    while time.time() < deadline and proc.poll() is None:
        if shard.is_file() and sum(1 for r in _lines(shard) if r["kind"] == "pair") >= total // 2:
            break
        time.sleep(0.2)
    assert proc.poll() is None, "the run finished before it could be killed"
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    done = [r for r in _lines(shard) if r["kind"] == "pair"]
    assert total // 2 <= len(done) < total and not out.exists()
    assert subprocess.run(cmd, env=env, capture_output=True).returncode == 0
    rows = _lines(out)[1:]
    keys = [pair_key(r) for r in rows]
    assert len(keys) == len(set(keys)) == total
    assert set(keys) == {pair_key(p) for p in read_pairs(dataset)}
    before = {pair_key(r): r["rotation_error"] for r in done}
    assert all(before[pair_key(r)] == r["rotation_error"] for r in rows if pair_key(r) in before)  # kept, not redone


def test_torn_last_line_is_dropped_and_redone(dataset, tmp_path):
    out = tmp_path / "t.jsonl"
    run_eval(dataset, out, "light", FAST, limit=2, progress=False)
    lines = out.read_text().splitlines()
    parts = tmp_path / "t.jsonl.parts"
    parts.mkdir()
    (parts / "rank0.jsonl").write_text(lines[0] + "\n" + lines[2][: len(lines[2]) // 2])  # killed mid-write
    out.write_text("\n".join(lines[:2]) + "\n")
    run_eval(dataset, out, "light", FAST, limit=2, progress=False)
    rows = _lines(out)[1:]
    assert [pair_key(r) for r in rows] == [pair_key(p) for p in read_pairs(dataset)[:2]]


@pytest.mark.slow
def test_two_cpu_processes_give_the_same_pairs_as_one(dataset, tmp_path):
    one = run_eval(dataset, tmp_path / "one.jsonl", "light", FAST, limit=8, progress=False)
    cmd, env = _cli("eval", dataset, "--out", tmp_path / "two.jsonl", "--config", "light", "--quiet", "--limit", 8,
                    "--devices", 2, "--strategy", "ddp", *FAST)
    done = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr[-2000:]
    a = {pair_key(r): r for r in _lines(one)[1:]}
    b = {pair_key(r): r for r in _lines(tmp_path / "two.jsonl")[1:]}
    assert a.keys() == b.keys() and len(a) == 8
    assert {r["rank"] for r in b.values()} == {0, 1}  # both ranks worked
    for k in a:
        np.testing.assert_allclose(a[k]["estimate"]["rotation"], b[k]["estimate"]["rotation"], atol=1e-9)
        assert a[k]["rotation_error"] == pytest.approx(b[k]["rotation_error"], abs=1e-9)
    # sharded by reference: each (object, reference) on one rank only
    by_ref = {}
    for r in b.values():
        by_ref.setdefault((r["object"], r["reference_index"]), set()).add(r["rank"])
    assert all(len(v) == 1 for v in by_ref.values())


def test_bad_input_is_refused(dataset, tmp_path):
    import shutil

    with pytest.raises(ValueError, match=r"\.jsonl"):
        run_eval(dataset, tmp_path / "r.txt", "light", FAST, progress=False)
    broken = tmp_path / "broken"
    shutil.copytree(dataset / "procedural_300101", broken)
    (broken / "images" / "002.png").unlink()
    with pytest.raises(ValueError, match="002.png is missing"):
        run_eval(broken, tmp_path / "b.jsonl", "light", FAST, progress=False)
    nomesh = tmp_path / "nomesh"
    shutil.copytree(dataset / "procedural_300101", nomesh)
    spec = json.loads((nomesh / "poses.json").read_text())
    spec.pop("object")
    (nomesh / "poses.json").write_text(json.dumps(spec))
    with pytest.raises(ValueError, match="backbone.mesh is unset"):
        run_eval(nomesh, tmp_path / "n.jsonl", "light", FAST, progress=False)
    assert main(["eval", str(tmp_path / "nowhere"), "--out", str(tmp_path / "x.jsonl"), *FAST]) == 2


@pytest.mark.slow
def test_forty_oracle_pairs_through_eval_sigkill_and_report(tmp_path):
    """The acceptance run: ≥ 40 synthetic pairs, SIGKILL halfway, rerun, then the report."""
    from gen2sm.data.folder import render_folder_dataset

    root = tmp_path / "data"
    render_folder_dataset([f"procedural:{300200 + i}" for i in range(8)], 6, root, seed=2, size=64)
    assert len(read_pairs(root, include_self=False)) >= 40
    out = tmp_path / "r.jsonl"
    cmd, env = _cli("eval", root, "--out", out, "--config", "light", "--quiet", "--no-self", *FAST)
    shard = tmp_path / "r.jsonl.parts" / "rank0.jsonl"
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    while proc.poll() is None and not (shard.is_file() and sum(r["kind"] == "pair" for r in _lines(shard)) >= 20):
        time.sleep(0.2)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    assert subprocess.run(cmd, env=env, capture_output=True).returncode == 0
    _, rows = read_results(out)
    keys = [pair_key(r) for r in _lines(out)[1:]]
    assert len(keys) == len(set(keys)) == len(rows) == 40
    assert main(["report", str(out), "--out", str(tmp_path / "rep")]) == 0
    assert np.median([r["rotation_error"] for r in rows]) < 3.0


def test_a_complete_last_line_missing_only_its_newline_is_kept_not_cut(tmp_path):
    """A kill between a pair's JSON and its newline: the pair is done (the resume counts it), so it stays."""
    from gen2sm.eval.results import read_result_lines
    from gen2sm.eval.runner import _drop_torn_tail

    shard = tmp_path / "rank0.jsonl"
    shard.write_text('{"kind": "header"}\n{"kind": "pair", "object": "a", "reference_index": 0, "query_index": 1}')
    _drop_torn_tail(shard)
    assert shard.read_text().endswith("}\n") and [r["kind"] for _, r in read_result_lines(shard).rows] == ["header", "pair"]
    shard.write_text('{"kind": "header"}\n{"kind": "pair", "obj')  # killed mid-write: cut
    _drop_torn_tail(shard)
    assert shard.read_text() == '{"kind": "header"}\n'
