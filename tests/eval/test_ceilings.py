"""The ceilings: non-learned predictors on held-out pairs, and the CLI."""

import json

import numpy as np
import pytest
import torch

pytest.importorskip("pyrender")

from gen2sm.data.view_bank import render_prepared  # noqa: E402
from gen2sm.eval.ceilings import ceilings, pairs_of, rank1_rate  # noqa: E402


@pytest.fixture(scope="module")
def views():
    return render_prepared(["procedural:100000", "procedural:100001"], 3, seed=123)


def test_rank1_shares_ties_so_a_blind_predictor_is_at_chance():
    mse = torch.tensor([[1.0, 2.0, 3.0], [2.0, 1.0, 3.0], [1.0, 1.0, 1.0], [1.0, 1.0, 2.0]])
    assert rank1_rate(mse) == pytest.approx((1 + 0 + 1 / 3 + 1 / 2) / 4)


def test_geometry_orders_the_ceilings(views):
    pairs = pairs_of(views)
    assert len(pairs[0]) == 12 and all(views[c].object == views[t].object for c, t in zip(*pairs))
    res = ceilings(views, pairs)
    assert res["copy"]["gap"] == 0.0 and res["copy"]["rank1"] == pytest.approx(0.125)
    assert res["splat"]["gap"] > res["plane"]["gap"] > 0.02 and res["splat"]["rank1"] > 0.4
    with pytest.raises(ValueError, match="unknown predictor"):
        ceilings(views, pairs, ["mirror"])


def test_the_diagnose_command_prints_the_ceilings(tmp_path, capsys):
    from _tiny import tiny_folder

    from gen2sm.cli import main

    folder = tiny_folder(tmp_path)
    assert main(["diagnose", str(folder), "--objects", "1", "--views", "2", "--predictor", "model", "copy", "splat", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["pairs"] == 2 and set(out["rows"]) == {"model", "copy", "splat"}
    assert out["rows"]["model"]["timesteps"] == [200, 400, 600, 800] and out["rows"]["copy"]["gap"] == 0.0
    assert main(["diagnose", str(folder), "--objects", "1", "--views", "2", "--predictor", "copy"]) == 0
    assert "copy" in capsys.readouterr().out
    assert np.isfinite(out["rows"]["splat"]["gap"])


def test_the_camera_splat_predictor_is_the_pathway_and_reads_the_models_depth_network(tmp_path, capsys):
    from gen2sm.backbones.depth import DepthNet
    from gen2sm.backbones.pathways import depth_splat
    from gen2sm.backbones.shipped import build_shipped_unet, save_shipped
    from gen2sm.cli import main
    from gen2sm.eval.ceilings import predict_x0

    views = render_prepared(["procedural:100000"], 2, seed=123, size=16)
    with pytest.raises(ValueError, match="depth network"):
        ceilings(views, pairs_of(views), ["camera_splat"])
    net = DepthNet((8, 8, 8))
    cond, tgt = views
    pred = predict_x0("camera_splat", cond, tgt.pose, tgt.elevation - cond.elevation, tgt.azimuth - cond.azimuth, net)
    x = 2.0 * cond.image[None] - 1.0
    rad = lambda d: torch.tensor([np.radians(d)], dtype=torch.float32)  # noqa: E731
    want = depth_splat(x, net(cond.image[None]), rad(tgt.elevation - cond.elevation), rad(tgt.azimuth - cond.azimuth),
                       torch.zeros(1), cond_elevation=rad(cond.elevation))[0, :3]
    torch.testing.assert_close(pred, want.detach())
    splat = ("camera_rays", "camera_splat", "camera_film")
    from _tiny import SMALL

    folder = save_shipped(tmp_path / "m", build_shipped_unet(0, pathways=splat, **SMALL), {"pathways": list(splat)}, depth_net=net)
    assert main(["diagnose", str(folder), "--objects", "1", "--views", "2", "--predictor", "camera_splat", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert np.isfinite(out["rows"]["camera_splat"]["gap"]) and out["rows"]["camera_splat"]["pairs"] == 2
