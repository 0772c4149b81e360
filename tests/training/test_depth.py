"""The depth network: its nominal start, its folder, its loss, and that training fits rendered depth."""

import pytest
import torch

from gen2sm.backbones.depth import DepthNet
from gen2sm.training.depth import depth_error, depth_loss, train_depth


def test_an_untrained_network_predicts_the_nominal_plane_and_round_trips(tmp_path):
    net = DepthNet((8, 8, 16))
    x = torch.rand(2, 3, 16, 16)
    torch.testing.assert_close(net(x), torch.full((2, 1, 16, 16), 1.8))
    with torch.no_grad():
        for p in net.parameters():
            p.add_(0.01 * torch.randn_like(p))
    net.save(tmp_path / "d", {"note": "test"})
    back = DepthNet.from_pretrained(tmp_path / "d")
    torch.testing.assert_close(back(x), net.eval()(x))
    with pytest.raises(ValueError, match="depth-network folder"):
        DepthNet.from_pretrained(tmp_path / "nothing")
    with pytest.raises(ValueError, match="divisible by 4"):
        net(torch.rand(1, 3, 10, 10))


def test_the_loss_is_the_log_depth_l1_on_pixels_with_depth():
    depth = torch.tensor([[[1.0, 2.0], [0.0, 4.0]]])
    mask = torch.tensor([[[True, True], [True, False]]])
    pred = torch.tensor([[[[1.0, 1.0], [5.0, 5.0]]]])
    assert float(depth_loss(pred, depth, mask)) == pytest.approx((0.0 + abs(torch.log(torch.tensor(0.5)).item())) / 2)
    with pytest.raises(ValueError, match="no pixel"):
        depth_loss(pred, torch.zeros_like(depth), mask)


def test_training_fits_the_depth_of_synthetic_shapes():
    g = torch.Generator().manual_seed(0)
    n, s = 32, 16
    depth = torch.zeros(n, s, s)
    images = torch.ones(n, 3, s, s)
    mask = torch.zeros(n, s, s, dtype=torch.bool)
    for i in range(n):  # a square whose colour encodes its depth
        d = 1.4 + 0.8 * float(torch.rand((), generator=g))
        mask[i, 4:12, 4:12] = True
        depth[i][mask[i]] = d
        images[i, :, 4:12, 4:12] = torch.tensor([(d - 1.4) / 0.8, 0.2, 0.5])[:, None, None]
    before = depth_error(DepthNet((8, 16, 16)), images, depth, mask)
    net, history = train_depth(images, depth, mask, steps=150, batch_size=16, lr=3e-3, channels=(8, 16, 16), progress=False)
    after = depth_error(net, images, depth, mask)
    assert history[-1] < history[0] and after < 0.5 * before, (before, after)
    net2, history2 = train_depth(images, depth, mask, steps=5, batch_size=16, channels=(8, 16, 16), progress=False)
    net3, history3 = train_depth(images, depth, mask, steps=5, batch_size=16, channels=(8, 16, 16), progress=False)
    assert history2 == history3  # deterministic for a seed


def test_the_predicted_depth_splat_needs_a_network():
    pytest.importorskip("pyrender")
    from gen2sm.data.view_bank import render_prepared
    from gen2sm.eval.ceilings import ceilings, pairs_of

    views = render_prepared(["procedural:100000"], 2, seed=123)
    with pytest.raises(ValueError, match="depth network"):
        ceilings(views, pairs_of(views), ["splat_pred"])
    res = ceilings(views, pairs_of(views), ["splat_pred", "plane"], depth_net=DepthNet())
    assert abs(res["splat_pred"]["gap"] - res["plane"]["gap"]) < 0.05  # untrained: about the plane


def test_the_train_depth_command_writes_a_loadable_network(tmp_path, capsys):
    pytest.importorskip("pyrender")
    import json

    from gen2sm.cli import main

    assert main(["train-depth", str(tmp_path / "net"), "--objects", "1", "--views", "2", "--steps", "2", "--held-out", "1"]) == 0
    assert "median relative depth error" in capsys.readouterr().out
    info = json.loads((tmp_path / "net" / "config.json").read_text())["info"]
    assert info["steps"] == 2 and 0.0 <= info["held_out_median_relative_error"] < 1.0
    DepthNet.from_pretrained(tmp_path / "net")
    assert main(["train-depth", str(tmp_path / "bad"), "--steps", "0"]) == 2
