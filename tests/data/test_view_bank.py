"""View banks and prepared views: rendered like a model's inputs, saved and read back, depth through the look-at warp."""

import pytest
import torch

pytest.importorskip("pyrender")

from gen2sm.data.view_bank import ViewBank, prepare_view, render_prepared, render_view_bank  # noqa: E402


@pytest.fixture(scope="module")
def bank():
    return render_view_bank(["procedural:0", "procedural:1"], 5, seed=3, progress=False)


def test_bank_holds_prepared_views_and_round_trips(bank, tmp_path):
    assert len(bank) == 10 and bank.images.shape == (10, 3, 32, 32) and bank.images.dtype == torch.float16
    assert bank.objects == ["procedural:0", "procedural:1"] and bank.object_index.tolist() == [0] * 5 + [1] * 5
    assert float(bank.elevation.min()) >= -6.0 and float(bank.elevation.max()) <= 86.0
    # generation framing is the 220/256 thumbnail: more white border than the score framing
    assert float(bank.generation_images.float().mean()) > float(bank.images.float().mean())
    path = bank.save(tmp_path / "b.safetensors")
    back = ViewBank.load(path)
    assert back.objects == bank.objects and torch.equal(back.images, bank.images) and torch.equal(back.azimuth, bank.azimuth)
    sub = bank.subset([1])
    assert sub.objects == ["procedural:1"] and len(sub) == 5 and sub.object_index.tolist() == [0] * 5
    again = render_view_bank(["procedural:0"], 5, seed=3, progress=False)
    assert torch.equal(again.images, bank.images[:5])  # deterministic


def test_prepared_views_are_the_banks_views_with_their_depth(bank):
    views = render_prepared(["procedural:0", "procedural:1"], 5, seed=3)  # the bank's objects, views and seed
    assert [v.object for v in views] == ["procedural:0"] * 5 + ["procedural:1"] * 5
    assert torch.equal(torch.stack([v.image for v in views]).half(), bank.images)
    assert torch.equal(torch.tensor([v.elevation for v in views], dtype=torch.float32), bank.elevation)
    assert torch.equal(torch.tensor([v.azimuth for v in views], dtype=torch.float32), bank.azimuth)


def test_the_depth_of_a_prepared_view_is_the_renders_surface():
    from gen2sm.data.synthetic import Renderer, procedural_object

    with Renderer(procedural_object(5), size=128) as r:
        render = r.render(30.0, 60.0)
    v = prepare_view(render, size=32)
    assert v.depth.shape == (32, 32) and bool((v.depth[~v.mask] == 0).all()) and float((v.depth > 0).float().mean()) > 0.2
    # lift the model pixels with the looked-at camera, then project them into the original render
    ys, xs = torch.nonzero(v.depth > 0, as_tuple=True)
    pix = torch.stack([xs.double(), ys.double(), torch.ones_like(xs, dtype=torch.float64)], -1)
    cam = (pix @ torch.linalg.inv(v.K).T) * v.depth[ys, xs].double()[:, None]
    world = (cam - v.pose[:3, 3]) @ v.pose[:3, :3]
    P = torch.from_numpy(render.pose)
    raw = world @ P[:3, :3].T + P[:3, 3]
    K = torch.from_numpy(render.K)
    u = (K[0, 0] * raw[:, 0] / raw[:, 2] + K[0, 2]).round().long().clamp(0, 127)
    vv = (K[1, 1] * raw[:, 1] / raw[:, 2] + K[1, 2]).round().long().clamp(0, 127)
    d = torch.from_numpy(render.depth)[vv, u].double()
    ok = d > 0
    assert float(ok.double().mean()) > 0.95
    rel = ((raw[ok, 2] - d[ok]).abs() / d[ok]).median()
    assert float(rel) < 0.01, float(rel)  # the same surface point, seen from the render's camera
