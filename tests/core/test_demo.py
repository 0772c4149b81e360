"""The shipped model, the shipped example pair, `gen2sm demo` and `gen2sm diagnose`."""

import json

import numpy as np
import pytest
import torch

from gen2sm.backbones.shipped import load_shipped, shipped_path
from gen2sm.cli import main
from gen2sm.demo import DEMO_PAIR, demo_assets, render_demo_assets


def test_shipped_model_is_a_small_loadable_pathway_model_with_its_record():
    folder = shipped_path()
    size = sum(f.stat().st_size for f in folder.rglob("*") if f.is_file())
    assert size <= 25e6
    info = json.loads((folder / "gen2sm.json").read_text())
    assert info["latent"] == "pixel" and info["training"]["steps"] > 0
    assert (folder / "README.md").is_file() and (folder / "training.png").is_file()
    model = load_shipped()
    assert model.pixel and model.capabilities.image_size == 32 and model.dtype == torch.float32
    # the shipped model sees the camera through the depth splat, with its own depth network
    from gen2sm.backbones.depth import DepthNet
    from gen2sm.backbones.pathways import input_channels
    from gen2sm.backbones.shipped import SHIPPED_PATHWAYS

    assert model.pathways == tuple(sorted(SHIPPED_PATHWAYS)) and isinstance(model.depth_net, DepthNet)
    assert model.unet.config.in_channels == input_channels(3, SHIPPED_PATHWAYS) == 18
    assert (folder / "depth" / "model.safetensors").is_file()
    lo, hi = info["score_timestep_range"]  # where its diagnosed rank-1 is highest; presets read it
    assert 0.0 < lo < hi < 1.0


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


@pytest.fixture(scope="module")
def demo_result(tmp_path_factory):
    out = tmp_path_factory.mktemp("demo")
    assert main(["demo", "--out", str(out), "--quiet"]) == 0
    return out, json.loads((out / "result.json").read_text())


@pytest.mark.slow
def test_demo_runs_on_its_held_out_pair_and_beats_no_change(demo_result):
    out, result = demo_result
    assert result["pair"]["object"] == DEMO_PAIR["object"] and result["pair"]["viewpoint_change"] >= 60.0  # held out, far apart
    assert result["rotation_error_deg"] < result["baselines"]["no_change"]
    assert (out / "demo.png").is_file() and result["seconds"] > 0


@pytest.mark.slow
@pytest.mark.xfail(strict=True, reason="issue 9: the shipped model does not yet find its held-out demo pair within 30° "
                   "(the model card and the README give its error); remove the mark when it does")
def test_demo_finds_the_known_answer_within_30_degrees(demo_result):
    assert demo_result[1]["rotation_error_deg"] < 30.0


def test_diagnose_command_prints_the_gap(tmp_path, capsys):
    pytest.importorskip("pyrender")
    from _tiny import tiny_folder

    folder = tiny_folder(tmp_path)
    assert main(["diagnose", str(folder), "--objects", "1", "--views", "2", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["pairs"] == 2 and out["timesteps"] == [100, 250, 400, 600, 800] and len(out["gap"]) == 5
    assert main(["diagnose", str(folder), "--views", "1"]) == 2
    assert "--views" in capsys.readouterr().err
