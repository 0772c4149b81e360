"""Conversion of original LDM Zero123 checkpoints, on a tiny original-format checkpoint built here."""

import json
import pickle

import pytest
import torch
from _ldm import OpenAIVisual, unet_to_ldm, vae_to_ldm

from gen2sm.backbones.convert import clip_visual_to_hf, convert_checkpoint, load_checkpoint
from gen2sm.backbones.zero123 import Zero123Backbone
from gen2sm.cli import main

TINY_YAML = """
model:
  params:
    linear_start: 0.00085
    linear_end: 0.012
    timesteps: 1000
    scale_factor: 0.18215
    image_size: 32
    unet_config:
      params:
        image_size: 32
        in_channels: 8
        out_channels: 4
        model_channels: 32
        attention_resolutions: [1]
        num_res_blocks: 1
        channel_mult: [1, 2]
        num_heads: 2
        use_spatial_transformer: true
        transformer_depth: 1
        context_dim: 768
    first_stage_config:
      params:
        embed_dim: 4
        ddconfig: {double_z: true, z_channels: 4, resolution: 256, in_channels: 3, out_ch: 3, ch: 32,
                   ch_mult: [1, 2, 2, 2], num_res_blocks: 1, attn_resolutions: []}
"""


class Tiny:
    """A tiny Zero123 in diffusers form and the same weights as an original LDM checkpoint."""

    def __init__(self, root):
        from diffusers import AutoencoderKL, UNet2DConditionModel

        torch.manual_seed(0)
        self.unet = UNet2DConditionModel(
            sample_size=32, in_channels=8, out_channels=4, layers_per_block=1, block_out_channels=(32, 64),
            down_block_types=("CrossAttnDownBlock2D", "DownBlock2D"), up_block_types=("UpBlock2D", "CrossAttnUpBlock2D"),
            cross_attention_dim=768, attention_head_dim=2,
        )
        self.vae = AutoencoderKL(
            latent_channels=4, block_out_channels=(32, 64, 64, 64), layers_per_block=1,
            down_block_types=("DownEncoderBlock2D",) * 4, up_block_types=("UpDecoderBlock2D",) * 4, sample_size=256,
        )
        self.visual = OpenAIVisual(width=64, layers=2, patch=32, image=224, out_dim=768)
        self.projection = torch.nn.Linear(772, 768)
        self.ema_unet = {k: v + 0.01 * torch.randn_like(v) for k, v in self.unet.state_dict().items()}
        sd = unet_to_ldm(self.unet.state_dict(), 1, attention_up=[False, True])
        for k, v in unet_to_ldm(self.ema_unet, 1, attention_up=[False, True]).items():
            sd["model_ema." + "".join(k.split(".")[1:])] = v
        sd.update(vae_to_ldm(self.vae.state_dict(), 4))
        sd.update({"cond_stage_model.model.visual." + k: v.clone() for k, v in self.visual.state_dict().items()})
        sd.update({"cc_projection.weight": self.projection.weight.detach().clone(), "cc_projection.bias": self.projection.bias.detach().clone()})
        self.state_dict = sd
        self.ckpt = root / "105000.ckpt"
        torch.save({"state_dict": sd, "global_step": 105000, "epoch": 3, "pytorch-lightning_version": "1.4.2"}, self.ckpt)
        self.yaml = root / "tiny.yaml"
        self.yaml.write_text(TINY_YAML)


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    return Tiny(tmp_path_factory.mktemp("ckpt"))


@pytest.fixture(scope="module")
def converted(tiny, tmp_path_factory):
    return convert_checkpoint(tiny.ckpt, tmp_path_factory.mktemp("out") / "z", original_config=tiny.yaml)


def test_converted_weights_reproduce_the_original_modules(tiny, converted):
    bb = Zero123Backbone.from_pretrained(converted)
    x = torch.randn(2, 8, 32, 32, generator=torch.Generator().manual_seed(0))
    ctx = torch.randn(2, 1, 768, generator=torch.Generator().manual_seed(1))
    t = torch.tensor([400, 415])
    with torch.no_grad():
        assert torch.allclose(bb.unet(x, t, encoder_hidden_states=ctx).sample, tiny.unet(x, t, encoder_hidden_states=ctx).sample, atol=1e-5)
        img = torch.rand(1, 3, 256, 256) * 2 - 1
        assert torch.allclose(bb.vae.encode(img).latent_dist.mean, tiny.vae.encode(img).latent_dist.mean, atol=1e-5)
        z = torch.randn(1, 4, 32, 32)
        assert torch.allclose(bb.vae.decode(z).sample, tiny.vae.decode(z).sample, atol=1e-5)
        pix = torch.randn(2, 3, 224, 224)
        assert torch.allclose(bb.image_encoder(pixel_values=pix).image_embeds, tiny.visual(pix), atol=1e-4)
    assert torch.equal(bb.projection.weight, tiny.projection.weight.detach())
    info = json.loads((converted / "gen2sm.json").read_text())
    assert info["ema"] is False and info["checkpoint"] == "105000.ckpt" and info["image_encoder"] == "checkpoint"
    assert bb.identity()["ema"] is False
    sched = json.loads((converted / "scheduler" / "scheduler_config.json").read_text())
    assert (sched["beta_start"], sched["beta_end"], sched["beta_schedule"]) == (0.00085, 0.012, "scaled_linear")


def test_ema_weights_when_asked(tiny, tmp_path):
    out = convert_checkpoint(tiny.ckpt, tmp_path / "ema", ema=True, original_config=tiny.yaml, layout="clip_camera_projection")
    bb = Zero123Backbone.from_pretrained(out)
    sd = bb.unet.state_dict()
    assert all(torch.allclose(sd[k], v) for k, v in tiny.ema_unet.items())
    assert json.loads((out / "gen2sm.json").read_text())["ema"] is True and bb.identity()["ema"] is True
    assert (out / "clip_camera_projection").is_dir()


def test_clip_mapping_against_an_independent_reference():
    torch.manual_seed(3)
    ref = OpenAIVisual(width=128, layers=3, patch=16, image=64, out_dim=32)
    sd = {"visual." + k: v for k, v in ref.state_dict().items()}
    hf, cfg = clip_visual_to_hf(sd, "visual.")
    assert (cfg["hidden_size"], cfg["num_hidden_layers"], cfg["num_attention_heads"], cfg["image_size"], cfg["patch_size"]) == (128, 3, 2, 64, 16)
    x = torch.randn(2, 3, 64, 64)
    with torch.no_grad():
        assert torch.allclose(hf(pixel_values=x).image_embeds, ref(x), atol=1e-4)


def test_cli_convert(tiny, tmp_path, capsys):
    rc = main(["convert", str(tiny.ckpt), str(tmp_path / "c"), "--original-config", str(tiny.yaml), "--ema"])
    assert rc == 0 and "EMA" in capsys.readouterr().out
    assert (tmp_path / "c" / "unet" / "config.json").is_file()


class Evil:
    def __reduce__(self):
        return (print, ("this must never run",))


def test_untrusted_pickles_are_not_loaded(tmp_path, tiny):
    p = tmp_path / "evil.ckpt"
    with open(p, "wb") as f:
        pickle.dump({"state_dict": {}, "callback": Evil()}, f)
    with pytest.raises(ValueError, match="weights_only=True"):
        load_checkpoint(p)
    with pytest.raises(ValueError, match="does not exist"):
        load_checkpoint(tmp_path / "missing.ckpt")


def test_incomplete_checkpoints_are_refused(tiny, tmp_path):
    sd = {k: v for k, v in tiny.state_dict.items() if not k.startswith("cond_stage_model")}
    torch.save({"state_dict": sd}, tmp_path / "noclip.ckpt")
    with pytest.raises(ValueError, match="no CLIP image tower"):
        convert_checkpoint(tmp_path / "noclip.ckpt", tmp_path / "o1", original_config=tiny.yaml)
    sd = {k: v for k, v in tiny.state_dict.items() if not k.startswith("model_ema")}
    torch.save({"state_dict": sd}, tmp_path / "noema.ckpt")
    with pytest.raises(ValueError, match="no EMA weights"):
        convert_checkpoint(tmp_path / "noema.ckpt", tmp_path / "o2", ema=True, original_config=tiny.yaml)
    torch.save({"state_dict": {"x": torch.zeros(1)}}, tmp_path / "other.ckpt")
    with pytest.raises(ValueError, match="LDM Zero123"):
        convert_checkpoint(tmp_path / "other.ckpt", tmp_path / "o3", original_config=tiny.yaml)
    wrong = tmp_path / "wrong.yaml"
    wrong.write_text(TINY_YAML.replace("model_channels: 32", "model_channels: 64"))
    with pytest.raises(ValueError, match="unet: the checkpoint does not fit"):
        convert_checkpoint(tiny.ckpt, tmp_path / "o4", original_config=wrong)
