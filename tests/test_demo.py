"""The shipped model, the shipped example pair, `gen2sm demo` and `gen2sm diagnose`."""

import json

import numpy as np
import pytest
import torch

from gen2sm.backbones.zero123_tiny import load_tiny, shipped_path
from gen2sm.cli import main
from gen2sm.demo import DEMO_PAIR, demo_assets, render_demo_assets


def test_shipped_model_is_a_small_loadable_pathway_model_with_its_record():
    folder = shipped_path()
    size = sum(f.stat().st_size for f in folder.rglob("*") if f.is_file())
    assert size <= 25e6
    info = json.loads((folder / "gen2sm.json").read_text())
    assert info["latent"] == "pixel" and info["training"]["steps"] > 0
    assert (folder / "README.md").is_file() and (folder / "training.png").is_file()
    model = load_tiny()
    assert model.pixel and model.capabilities.image_size == 32 and model.dtype == torch.float32


def test_shipped_demo_pair_matches_its_definition(tmp_path):
    pytest.importorskip("pyrender")
    from PIL import Image

    from gen2sm.data.synthetic import read_render_meta

    render_demo_assets(tmp_path)
    for name in ("reference", "query"):
        shipped = demo_assets() / f"{name}.png"
        meta = read_render_meta(shipped)
        vp = meta["viewpoint"]
        assert [vp["elevation"], vp["azimuth"], vp["radius"]] == list(DEMO_PAIR[name]) and meta["object"] == DEMO_PAIR["object"]
        a, b = (np.asarray(Image.open(p), dtype=np.int16) for p in (shipped, tmp_path / f"{name}.png"))
        assert np.abs(a - b).mean() < 1.0  # re-rendered identically (up to the OpenGL driver)


@pytest.mark.slow
def test_demo_runs_and_finds_the_known_answer(tmp_path, capsys):
    assert main(["demo", "--out", str(tmp_path), "--quiet"]) == 0
    result = json.loads((tmp_path / "result.json").read_text())
    assert result["rotation_error_deg"] < 30.0
    assert (tmp_path / "demo.png").is_file() and "rotation error" in capsys.readouterr().out


def test_diagnose_command_prints_the_gap(tmp_path, capsys):
    pytest.importorskip("pyrender")
    from _tiny import tiny_folder

    folder = tiny_folder(tmp_path)
    assert main(["diagnose", str(folder), "--objects", "1", "--views", "2", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["pairs"] == 2 and out["timesteps"] == [100, 250, 400, 600, 800] and len(out["gap"]) == 5
    assert main(["diagnose", str(folder), "--views", "1"]) == 2
    assert "--views" in capsys.readouterr().err
