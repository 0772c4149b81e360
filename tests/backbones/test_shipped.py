"""The shipped architecture: its schedule, UNet, folder writer and loader, run by PixelBackbone."""

import json

import pytest
import torch
from _tiny import SMALL, small_unet, tiny_folder

from gen2sm.backbones.pixel import PixelBackbone
from gen2sm.backbones.zero123 import Zero123Backbone
from gen2sm.backbones.shipped import SHIPPED_SCHEDULER_CONFIG, SHIPPED_UNET_CONFIG, build_shipped_unet, load_shipped, shipped_scheduler


PATHWAYS = ("camera_rays", "camera_warp", "camera_film")


def _model(seed=0, **kw):
    return PixelBackbone(small_unet(seed), pathways=PATHWAYS, scheduler_config=SHIPPED_SCHEDULER_CONFIG, **kw)


def test_schedule_is_zero_terminal_snr_v_prediction():
    s = shipped_scheduler()
    ab = s.alphas_cumprod.double()
    assert s.config.prediction_type == "v_prediction" and s.config.timestep_spacing == "trailing"
    assert float(ab[-1]) == 0.0  # zero terminal SNR
    assert abs(float(ab[400]) - 0.3919) < 1e-3 and abs(float(ab[0]) - 0.99915) < 1e-4
    m = _model()
    torch.testing.assert_close(m.alphas_cumprod, ab)
    assert m.capabilities.prediction_type == "v_prediction" and m.capabilities.latent_shape == (3, 16, 16)


def test_shipped_architecture_fits_its_pathways_and_its_size_budget():
    from gen2sm.backbones.pathways import input_channels
    from gen2sm.backbones.shipped import SHIPPED_PATHWAYS, SHIPPED_PROVENANCE

    cfg = SHIPPED_UNET_CONFIG  # the default input is that of the default pathways; another set changes only it
    assert cfg["in_channels"] == input_channels(cfg["out_channels"], SHIPPED_PROVENANCE["pathways"])
    unet = build_shipped_unet(0, dtype=torch.float32, pathways=SHIPPED_PATHWAYS)
    assert unet.config.in_channels == input_channels(3, SHIPPED_PATHWAYS)
    n = sum(p.numel() for p in unet.parameters())
    assert 5e6 < n < 12.5e6  # fits the 25 MB budget in fp16


def test_pixel_encoding_is_the_image():
    m = _model()
    img = torch.rand(2, 3, 64, 64)
    cond = m.encode(img)
    assert set(cond.tensors) == {"concat"}
    x0 = m.encode_target(img)
    expected = 2 * torch.nn.functional.interpolate(img, size=(16, 16), mode="bilinear", antialias=True, align_corners=False) - 1
    torch.testing.assert_close(x0, expected)
    torch.testing.assert_close(cond["concat"], expected)


def test_v_prediction_is_converted_to_epsilon_exactly():
    m = _model()
    x0 = torch.rand(3, 3, 16, 16) * 2 - 1
    eps = torch.randn_like(x0)
    t = torch.tensor([10, 400, 900])
    ab = m.alphas_cumprod[t].float().view(-1, 1, 1, 1)
    x_t = m.add_noise(x0, eps, t)
    v = ab.sqrt() * eps - (1 - ab).sqrt() * x0

    class Stub(torch.nn.Module):  # returns the true v: the converted noise must equal eps
        config = m.unet.config

        def forward(self, inp, t, encoder_hidden_states=None, class_labels=None):
            return type("O", (), {"sample": v})()

    m.unet = Stub()
    out = m.predict_noise(x_t, t, m.encode(torch.rand(3, 3, 16, 16)), torch.zeros(3), torch.zeros(3), torch.zeros(3), torch.zeros(3))
    torch.testing.assert_close(out, eps, atol=1e-5, rtol=0)


def test_unconditional_branch_zeroes_condition_rays_and_label():
    m = _model()
    seen = {}

    def spy(inp, t, encoder_hidden_states=None, class_labels=None):
        seen["inp"], seen["labels"] = inp, class_labels
        return type("O", (), {"sample": torch.zeros(inp.shape[0], 3, 16, 16)})()

    m.unet.forward = spy
    cond = m.encode(torch.rand(1, 3, 16, 16))
    m.predict_noise(torch.randn(1, 3, 16, 16), torch.tensor([400]), cond, torch.tensor([0.1]), torch.tensor([1.0]), torch.zeros(1),
                    torch.tensor([0.3]), guidance=3.0)
    inp, labels = seen["inp"], seen["labels"]
    assert inp.shape == (2, 16, 16, 16)
    assert float(inp[0, 3:].abs().max()) == 0 and float(labels[0].abs().max()) == 0  # [uncond, cond]
    assert float(inp[1, 3:6].abs().max()) > 0 and float(labels[1].abs().max()) > 0


def test_pose_gradient_flows_and_prediction_depends_on_the_pose():
    m = _model()
    cond = m.encode(torch.rand(2, 3, 16, 16))
    x_t = torch.randn(2, 3, 16, 16)
    t = torch.tensor([400, 415])
    da = torch.tensor([0.5, 2.0], requires_grad=True)
    de = torch.tensor([0.1, -0.2], requires_grad=True)
    ce = torch.tensor([0.5, 0.2])
    out = m.predict_noise(x_t, t, cond, de, da, torch.zeros(2), ce)
    out.pow(2).mean().backward()
    assert float(da.grad.abs().min()) > 0 and float(de.grad.abs().min()) > 0
    other = m.predict_noise(x_t, t, cond, de.detach(), da.detach() + 1.0, torch.zeros(2), ce)
    assert float((other - out.detach()).abs().max()) > 1e-4
    higher = m.predict_noise(x_t, t, cond, de.detach(), da.detach(), torch.zeros(2), ce + 0.5)
    assert float((higher - out.detach()).abs().max()) > 1e-5  # the geometry uses the condition elevation
    with pytest.raises(ValueError, match="cond_elevation"):
        m.predict_noise(x_t, t, cond, de.detach(), da.detach(), torch.zeros(2))


def test_generate_is_seeded_and_accepts_shared_initial_noise():
    m = _model()
    cond = m.encode(torch.rand(1, 3, 16, 16)).select(torch.zeros(3, dtype=torch.int64))
    args = (torch.zeros(3), torch.tensor([0.0, 1.0, 2.0]), torch.zeros(3))
    a = m.generate(cond, *args, steps=3, generator=torch.Generator().manual_seed(1), cond_elevation=torch.tensor([0.2])).images
    b = m.generate(cond, *args, steps=3, generator=torch.Generator().manual_seed(1), cond_elevation=torch.tensor([0.2])).images
    assert a.shape == (3, 3, 16, 16) and torch.equal(a, b) and float(a.min()) >= 0 and float(a.max()) <= 1
    noise = torch.randn(1, 3, 16, 16).expand(3, -1, -1, -1)
    c = m.generate(cond.select(torch.zeros(3, dtype=torch.int64)), torch.zeros(3), torch.zeros(3), torch.zeros(3), steps=3, eta=0.0,
                   initial_noise=noise, cond_elevation=torch.zeros(3)).images
    torch.testing.assert_close(c[0], c[2])  # same pose, same start noise, deterministic DDIM
    with pytest.raises(ValueError, match="initial_noise must have shape"):
        m.generate(cond, *args, steps=2, initial_noise=torch.randn(2, 3, 16, 16), cond_elevation=torch.zeros(3))


def test_folder_round_trip_fp16_and_identity(tmp_path):
    folder = tiny_folder(tmp_path, dtype=torch.float16)
    m = PixelBackbone.from_pretrained(folder)
    assert m.pixel and m.dtype == torch.float32 and m.pathways == ("camera_film", "camera_rays", "camera_warp")
    ident = m.identity()
    assert ident["pathways"] == ["camera_film", "camera_rays", "camera_warp"] and ident["prediction_type"] == "v_prediction"
    assert m.capabilities.pose_signature == "relative+condition_elevation"
    ref = small_unet(0).half().float()
    x = torch.randn(1, 16, 16, 16)
    with torch.no_grad():
        torch.testing.assert_close(m.unet(x, torch.tensor([3]), encoder_hidden_states=None, class_labels=torch.zeros(1, 4)).sample,
                                   ref(x, torch.tensor([3]), encoder_hidden_states=None, class_labels=torch.zeros(1, 4)).sample)
    assert load_shipped(folder).identity()["source"] == str(folder)


def test_bad_folders_and_components_are_named(tmp_path):
    folder = tiny_folder(tmp_path)
    cfg = json.loads((folder / "gen2sm.json").read_text())
    (folder / "gen2sm.json").write_text(json.dumps({**cfg, "prediction_type": "epsilon"}))
    with pytest.raises(ValueError, match="prediction_type"):
        PixelBackbone.from_pretrained(folder)
    (folder / "gen2sm.json").write_text(json.dumps(cfg))
    (folder / "scheduler" / "scheduler_config.json").unlink()
    with pytest.raises(ValueError, match="scheduler"):
        PixelBackbone.from_pretrained(folder)
    with pytest.raises(ValueError, match="no model of the shipped architecture"):
        load_shipped(tmp_path / "nothing")
    with pytest.raises(ValueError, match="input channels"):
        PixelBackbone(build_shipped_unet(0, **{**SMALL, "in_channels": 6}), pathways=PATHWAYS, scheduler_config=SHIPPED_SCHEDULER_CONFIG)
    with pytest.raises(ValueError, match="camera_film"):
        PixelBackbone(build_shipped_unet(0, **{**SMALL, "class_embed_type": None}), pathways=PATHWAYS,
                        scheduler_config=SHIPPED_SCHEDULER_CONFIG)
    with pytest.raises(ValueError, match="scheduler_config"):
        PixelBackbone(small_unet(), pathways=PATHWAYS)


def test_real_zero123_path_keeps_its_schedule():
    real = Zero123Backbone.random("tiny")
    assert not real.pixel and real.prediction_type == "epsilon" and real.capabilities.latent_shape == (4, 32, 32)
