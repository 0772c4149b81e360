"""SV3D_p generator: every published convention as a known-answer test on tiny fixtures.

Fixtures are built (seeded) and saved by the tests themselves into tmp_path; no weights are
committed and nothing is downloaded. Sampler runs use 1–2 steps.
"""

import math
import types
from pathlib import Path

import numpy as np
import pytest
import torch
from omegaconf import OmegaConf

from gen2sm.generators.base import GeneratorOutput
from gen2sm.generators.layouts import sv3d_orbit
from gen2sm.generators.sv3d import (
    LATENT_SCALE,
    SV3DGenerator,
    camera_ids,
    check_components,
    clip_input,
    edm_sigmas,
    edm_v_scalings,
    random_components,
    sv3d_unet_class,
    triangle_guidance,
)

CONFIGS = Path(__file__).resolve().parents[2] / "gen2sm" / "configs" / "generator"


@pytest.fixture(scope="module")
def gen():
    return SV3DGenerator.random(steps=2)


@pytest.fixture(scope="module")
def view():
    from gen2sm.images import load_view

    img = np.full((96, 96, 3), 255, np.uint8)
    img[30:70, 20:80] = (200, 60, 40)
    img[40:60, 40:55] = (30, 90, 200)
    return load_view(img)


def _capture_unet_calls(unet):
    calls = []

    def hook(module, args, kwargs):
        calls.append({"sample": args[0].detach().clone(), "t": args[1].detach().clone(),
                      "context": kwargs["encoder_hidden_states"].detach().clone(),
                      "ids": kwargs["added_time_ids"].detach().clone()})

    return calls, unet.register_forward_pre_hook(hook, with_kwargs=True)


# -- per-frame camera conditioning ----------------------------------------------------------------
def test_camera_ids_default_orbit_known_answers():
    el, az = sv3d_orbit(30.0)
    assert az[0].item() == pytest.approx(360.0 / 21) and az[0].item() == pytest.approx(17.142857, abs=1e-6)
    assert az[19].item() == pytest.approx(342.857143, abs=1e-6) and az[20].item() == 0.0
    ids = camera_ids(el, az, 1e-5)
    assert ids.shape == (21, 3) and ids.dtype == torch.float64
    assert torch.allclose(ids[:, 0], torch.full((21,), 1e-5, dtype=torch.float64))
    assert torch.allclose(ids[:, 1], torch.full((21,), math.radians(60.0), dtype=torch.float64))  # polar = 90 - el
    assert ids[0, 2].item() == pytest.approx(math.radians(360.0 / 21))  # radians, not degrees
    assert ids[19, 2].item() == pytest.approx(math.radians(342.857142857))
    assert ids[20, 2].item() == 0.0
    # relative to frame 20, mod 360: shifting every azimuth changes nothing; below the horizon polar > 90 deg
    assert torch.allclose(camera_ids(el, az + 250.0)[:, 2], ids[:, 2])
    assert camera_ids([-10.0, 5.0], [10.0, 20.0])[:, 1].tolist() == pytest.approx([math.radians(100.0), math.radians(85.0)])
    assert camera_ids([0.0, 0.0], [10.0, 20.0])[0, 2].item() == pytest.approx(math.radians(350.0))


def _fake_unet(d):
    from diffusers.models.embeddings import Timesteps

    cfg = types.SimpleNamespace(addition_time_embed_dim=d, projection_class_embeddings_input_dim=5 * d)
    return types.SimpleNamespace(config=cfg, add_time_proj=Timesteps(d, True, downscale_freq_shift=0))


@pytest.mark.parametrize("d", [256, 16])  # the real [P1] config (1280 = 256 | 512 | 512) and the tiny one
def test_sinusoidal_embedding_layout_and_width(d):
    cls = sv3d_unet_class()
    ids = camera_ids(*sv3d_orbit(20.0)).float()[None]  # (1, 21, 3)
    emb = cls.camera_embedding(_fake_unet(d), ids)
    assert emb.shape == (21, 5 * d)

    def sinusoid(v, width):
        half = width // 2
        freqs = torch.exp(-math.log(1e4) * torch.arange(half, dtype=torch.float64) / half)
        a = v.double()[:, None] * freqs[None]
        return torch.cat([torch.cos(a), torch.sin(a)], dim=-1)  # [cos | sin], max_period 1e4

    ids = ids[0]
    assert torch.allclose(emb[:, :d].double(), sinusoid(ids[:, 0], d), atol=1e-5)
    assert torch.allclose(emb[:, d:3 * d].double(), sinusoid(ids[:, 1], 2 * d), atol=1e-5)
    assert torch.allclose(emb[:, 3 * d:].double(), sinusoid(ids[:, 2], 2 * d), atol=1e-5)
    assert torch.allclose(emb[:, d], torch.cos(ids[:, 1]), atol=1e-6)      # first polar column: cos(polar)
    assert torch.allclose(emb[:, 3 * d], torch.cos(ids[:, 2]), atol=1e-6)  # first azimuth column: cos(azimuth)


def test_stock_layout_is_refused():
    cls = sv3d_unet_class()
    fake = _fake_unet(16)
    fake.config.projection_class_embeddings_input_dim = 48  # SVD-like: 3 ids x 16
    with pytest.raises(ValueError, match="5 \\* addition_time_embed_dim"):
        cls.camera_embedding(fake, torch.zeros(1, 21, 3))
    vae = types.SimpleNamespace(config=types.SimpleNamespace(latent_channels=4))
    enc = types.SimpleNamespace(config=types.SimpleNamespace(projection_dim=32))
    unet = types.SimpleNamespace(config=types.SimpleNamespace(in_channels=8, out_channels=4, addition_time_embed_dim=256,
                                                              projection_class_embeddings_input_dim=768, cross_attention_dim=32,
                                                              sample_size=8))
    with pytest.raises(ValueError, match="SV3D_p"):
        check_components(unet, vae, enc)


def _stock_copy(unet):
    from diffusers import UNetSpatioTemporalConditionModel

    stock = UNetSpatioTemporalConditionModel(**{k: v for k, v in unet.config.items() if not k.startswith("_")})
    stock.load_state_dict(unet.state_dict())
    return stock.eval()


def _inputs(unet, frames=21, batch=1):
    g = torch.Generator().manual_seed(1)
    s = int(unet.config.sample_size)
    sample = torch.randn(batch, frames, 8, s, s, generator=g)
    context = torch.randn(batch, 1, int(unet.config.cross_attention_dim), generator=g)
    return sample, context


def test_per_frame_embedding_differs_between_frames_the_stock_one_does_not(gen):
    unet = gen.unet
    stock = _stock_copy(unet)
    sample, context = _inputs(unet)
    ids = camera_ids(*sv3d_orbit(10.0)).float()[None]
    got = {}

    def grab(name):
        return lambda m, a, kw: got.__setitem__(name, kw["temb"].detach().clone())

    h1 = unet.down_blocks[0].register_forward_pre_hook(grab("sv3d"), with_kwargs=True)
    h2 = stock.down_blocks[0].register_forward_pre_hook(grab("stock"), with_kwargs=True)
    try:
        with torch.no_grad():
            unet(sample, torch.tensor([0.3]), encoder_hidden_states=context, added_time_ids=ids)
            stock(sample, torch.tensor([0.3]), encoder_hidden_states=context, added_time_ids=torch.rand(1, 5))
    finally:
        h1.remove()
        h2.remove()
    assert got["sv3d"].shape == got["stock"].shape == (21, 4 * 32)
    diffs = (got["sv3d"][1:] - got["sv3d"][:1]).abs().amax(dim=1)
    assert bool((diffs > 1e-4).all()), "every frame must get its own camera embedding"
    assert torch.equal(got["stock"], got["stock"][:1].expand_as(got["stock"]))  # stock: one embedding for all frames
    # the subclass's embedding is the stock time embedding + add_embedding(per-frame sinusoids)
    with torch.no_grad():
        expected = unet.time_embedding(unet.time_proj(torch.tensor([0.3])))
        expected = expected + unet.add_embedding(unet.camera_embedding(ids))
    assert torch.allclose(got["sv3d"], expected, atol=1e-5)


def test_forward_equals_the_stock_forward_when_the_vector_is_the_same(gen):
    """Everything but the embedding is the installed stock forward: equal outputs for one shared vector."""
    unet = gen.unet
    stock = _stock_copy(unet)
    sample, context = _inputs(unet, batch=2)
    ids = torch.tensor([1e-5, 1.2, 0.7]).expand(2, 21, 3)
    with torch.no_grad():
        vec = unet.camera_embedding(ids[:, :1])  # (2, 5d): frame 0 of each item

        class Fixed(torch.nn.Module):
            def forward(self, _):
                return vec

        stock.add_time_proj = Fixed()
        ours = unet(sample, torch.tensor(0.8), encoder_hidden_states=context, added_time_ids=ids).sample
        theirs = stock(sample, torch.tensor(0.8), encoder_hidden_states=context, added_time_ids=torch.zeros(2, 1)).sample
    assert ours.shape == (2, 21, 4, 8, 8)
    assert torch.allclose(ours, theirs, atol=1e-5)


# -- sampler ---------------------------------------------------------------------------------------
def test_edm_v_scalings_known_answers():
    c_skip, c_out, c_in, c_noise = edm_v_scalings(1.0)
    assert (c_skip.item(), c_out.item(), c_in.item(), c_noise.item()) == pytest.approx((0.5, -1 / math.sqrt(2), 1 / math.sqrt(2), 0.0))
    c_skip, c_out, c_in, c_noise = edm_v_scalings(700.0)
    assert c_skip.item() == pytest.approx(1 / (700.0 ** 2 + 1)) and c_in.item() == pytest.approx(1 / math.sqrt(700.0 ** 2 + 1))
    assert c_out.item() == pytest.approx(-700.0 / math.sqrt(700.0 ** 2 + 1)) and c_noise.item() == pytest.approx(0.25 * math.log(700.0))
    # v-prediction: with F = the true v of the VP-normalised input, D(x, sigma) is exactly x0
    g = torch.Generator().manual_seed(0)
    x0, eps = torch.randn(5, generator=g, dtype=torch.float64), torch.randn(5, generator=g, dtype=torch.float64)
    for sigma in (0.002, 0.5, 3.0, 700.0):
        c_skip, c_out, c_in, _ = edm_v_scalings(sigma)
        alpha, s = 1 / math.sqrt(1 + sigma ** 2), sigma / math.sqrt(1 + sigma ** 2)
        v = alpha * eps - s * x0
        x = x0 + sigma * eps
        assert torch.allclose(c_skip * x + c_out * v, x0, atol=1e-9)


def test_edm_sigma_schedule():
    s = edm_sigmas(50)
    assert s.shape == (51,) and s[0].item() == pytest.approx(700.0) and s[-2].item() == pytest.approx(0.002) and s[-1].item() == 0.0
    assert bool((s[1:] < s[:-1]).all())
    roots = s[:-1] ** (1 / 7)
    steps = roots[1:] - roots[:-1]
    assert torch.allclose(steps, steps[:1].expand_as(steps), atol=1e-12)  # rho-7 spacing: sigma^(1/7) linear
    assert torch.allclose(roots[[0, -1]], torch.tensor([700.0 ** (1 / 7), 0.002 ** (1 / 7)], dtype=torch.float64))
    assert edm_sigmas(1).tolist() == pytest.approx([700.0, 0.0])


def test_sigmas_agree_with_diffusers_svd_scheduler():
    """[D1][D2]: EulerDiscreteScheduler with SVD's config has the same Karras sigmas, t = c_noise and init noise."""
    from diffusers import EulerDiscreteScheduler

    sched = EulerDiscreteScheduler(
        num_train_timesteps=1000, beta_start=0.00085, beta_end=0.012, beta_schedule="scaled_linear", prediction_type="v_prediction",
        interpolation_type="linear", use_karras_sigmas=True, sigma_min=0.002, sigma_max=700.0, timestep_spacing="leading",
        timestep_type="continuous", steps_offset=1,
    )
    sched.set_timesteps(25)
    ours = edm_sigmas(25)
    assert torch.allclose(sched.sigmas.double(), ours, rtol=1e-5)
    assert torch.allclose(sched.timesteps.double(), edm_v_scalings(ours[:-1])[3], atol=1e-5)
    assert float(sched.init_noise_sigma) == pytest.approx(math.sqrt(1 + 700.0 ** 2), rel=1e-6)


def test_triangle_guidance_values():
    g = triangle_guidance(21, 2.5, 1.0)
    assert g.shape == (21,)
    assert (g[0].item(), g[10].item(), g[20].item()) == pytest.approx((1.0, 2.5, 1.0))
    assert g[5].item() == pytest.approx(1.75) and torch.allclose(g, g.flip(0))
    assert bool((g >= 1.0).all() and (g <= 2.5).all())


def test_guided_denoiser_combines_per_frame(gen, monkeypatch):
    """D = c_skip x + c_out F per row, then D_u + scale_f (D_c - D_u): here F_u = 0, F_c = 1."""
    frames = 21

    def fake(sample, t, encoder_hidden_states, added_time_ids):
        out = torch.zeros(2, frames, 4, *sample.shape[-2:])
        out[1] = 1.0
        return types.SimpleNamespace(sample=out)

    monkeypatch.setattr(gen.unet, "forward", fake)
    x = torch.randn(frames, 4, 8, 8)
    cond = {"crossattn": torch.ones(1, 1, 32), "concat": torch.ones(1, 4, 8, 8)}
    scale = triangle_guidance()
    den = gen.denoise(x, 2.0, cond, camera_ids(*sv3d_orbit(0.0)), scale)
    c_skip, c_out, _, _ = (float(c) for c in edm_v_scalings(2.0))
    assert torch.allclose(den, c_skip * x + c_out * scale.float().view(-1, 1, 1, 1), atol=1e-6)


# -- conditioning ----------------------------------------------------------------------------------
def test_concat_is_the_unscaled_vae_mode_and_clip_sees_the_clean_image(view):
    gen = SV3DGenerator.random(cond_aug=0.3)  # a large noise level, so that its presence shows
    x = gen.model_input(view.image)
    assert x.shape == (1, 3, 32, 32) and float(x.min()) >= -1.0 and float(x.max()) <= 1.0
    seen = []
    h = gen.image_encoder.register_forward_pre_hook(lambda m, a, kw: seen.append(kw["pixel_values"].clone()), with_kwargs=True)
    try:
        cond = gen.condition(x, torch.Generator().manual_seed(5))
    finally:
        h.remove()
    noise = torch.randn(x.shape, generator=torch.Generator().manual_seed(5))
    with torch.no_grad():
        expected = gen.vae.encode(x + 0.3 * noise).latent_dist.mode()
        clean_mode = gen.vae.encode(x).latent_dist.mode()
        embeds = gen.image_encoder(pixel_values=clip_input(x, 224)).image_embeds
    assert cond["concat"].shape == (1, 4, 8, 8)
    assert torch.allclose(cond["concat"], expected, atol=1e-6)  # mode of the noisy image, not x 0.18215
    assert not torch.allclose(cond["concat"], clean_mode, atol=1e-3)
    assert not torch.allclose(cond["concat"], expected * LATENT_SCALE, atol=1e-3)
    assert len(seen) == 1 and torch.allclose(seen[0], clip_input(x, 224))  # CLIP: the clean image
    assert torch.allclose(cond["crossattn"], embeds[:, None], atol=1e-6) and cond["crossattn"].shape == (1, 1, 32)


def test_clip_input_normalisation():
    x = torch.zeros(1, 3, 576, 576)  # mid-grey in [-1, 1]
    out = clip_input(x, 224)
    assert out.shape == (1, 3, 224, 224)
    expected = (0.5 - torch.tensor([0.48145466, 0.4578275, 0.40821073])) / torch.tensor([0.26862954, 0.26130258, 0.27577711])
    assert torch.allclose(out[0, :, 100, 100], expected, atol=1e-5)
    white = clip_input(torch.ones(1, 3, 64, 64), 224)  # a flat image stays flat (no crop, no ringing)
    assert torch.allclose(white, white[:, :, :1, :1].expand_as(white), atol=1e-5)


def test_uncond_branch_zeroes_crossattn_and_concat_keeps_the_vector(gen, view):
    calls, h = _capture_unet_calls(gen.unet)
    try:
        gen.sample(view.image, *sv3d_orbit(25.0))
    finally:
        h.remove()
    assert len(calls) == gen.steps
    first = calls[0]
    assert first["sample"].shape == (2, 21, 8, 8, 8)
    x_in = gen.model_input(view.image)
    cond = gen.condition(x_in, torch.Generator().manual_seed(gen.seed))
    assert torch.equal(first["sample"][0, :, 4:], torch.zeros_like(first["sample"][0, :, 4:]))
    assert torch.allclose(first["sample"][1, :, 4:], cond["concat"].expand(21, -1, -1, -1))
    assert torch.equal(first["context"][0], torch.zeros_like(first["context"][0]))
    assert torch.allclose(first["context"][1], cond["crossattn"][0])
    ids = camera_ids(*sv3d_orbit(25.0)).float()
    assert torch.equal(first["ids"][0], first["ids"][1]) and torch.allclose(first["ids"][0], ids)
    assert first["t"].item() == pytest.approx(0.25 * math.log(700.0))  # c_noise of sigma_max
    # the noisy half is c_in x with x = randn * sqrt(1 + 700^2) (after the conditioning's own draw)
    g = torch.Generator().manual_seed(gen.seed)
    torch.randn(x_in.shape, generator=g)
    x0 = torch.randn(21, 4, 8, 8, generator=g) * math.sqrt(1 + 700.0 ** 2)
    c_in = float(edm_v_scalings(700.0)[2])
    assert torch.allclose(first["sample"][1, :, :4], c_in * x0, atol=1e-5)
    assert torch.equal(first["sample"][0, :, :4], first["sample"][1, :, :4])


def test_elevations_setting_reaches_the_model(view, backbone):
    els = [float(e) for e in np.linspace(-10.0, 30.0, 21)]
    gen = SV3DGenerator.random(steps=1, elevations=els)
    calls, h = _capture_unet_calls(gen.unet)
    try:
        out = gen.generate(backbone, view, 30.0)
    finally:
        h.remove()
    assert torch.allclose(calls[0]["ids"][1, :, 1].double(), torch.deg2rad(90.0 - torch.tensor(els, dtype=torch.float64)), atol=1e-6)
    assert len(out) == 21
    with pytest.raises(ValueError):
        SV3DGenerator.random(elevations=[10.0, 20.0])


# -- the generator ---------------------------------------------------------------------------------
def test_smoke_generate(gen, backbone, view):
    out = gen.generate(backbone, view, 30.0)
    assert isinstance(out, GeneratorOutput) and len(out) == 21
    assert out.images.shape == (21, 3, 256, 256) and out.images.dtype == torch.float32
    assert float(out.images.min()) >= 0.0 and float(out.images.max()) <= 1.0
    assert out.elevation.shape == out.azimuth.shape == (21,) and len(out.meta) == 21
    assert bool((out.elevation.abs() <= 90).all())
    assert gen.license == "n/a (random weights)"
    ident = gen.identity()
    assert ident["class"] == "gen2sm.generators.sv3d.SV3DGenerator" and ident["source"] == "random:tiny:0"
    assert (ident["steps"], ident["guidance"], ident["cond_aug"], ident["seed"], ident["dtype"]) == (2, [1.0, 2.5], 1e-5, 0, "float32")
    import json

    json.dumps(ident)


def test_deterministic_for_a_seed(gen, view):
    el, az = sv3d_orbit(15.0)
    a = gen.sample(view.image, el, az)
    b = gen.sample(view.image, el, az)
    assert a.shape == (21, 3, 32, 32) and torch.equal(a, b)
    torch.manual_seed(123)  # the global RNG plays no part
    assert torch.equal(gen.sample(view.image, el, az), a)
    other = SV3DGenerator(gen.unet, gen.vae, gen.image_encoder, steps=2, seed=1)
    assert not torch.equal(other.sample(view.image, el, az), a)


def test_missing_elevation_error(gen, backbone, view):
    with pytest.raises(ValueError, match="ref-elevation.*one2345"):
        gen.generate(backbone, view, None)


# -- loading ---------------------------------------------------------------------------------------
def _write_folder(root: Path) -> None:
    unet, vae, enc = random_components("tiny", seed=0)
    unet.save_pretrained(str(root / "unet"))
    vae.save_pretrained(str(root / "vae"))
    enc.save_pretrained(str(root / "image_encoder"))


def test_loader_reads_a_p1_layout_folder(tmp_path, gen, view):
    import json

    _write_folder(tmp_path)
    cfg = json.loads((tmp_path / "unet" / "config.json").read_text())
    assert cfg["_class_name"] == "SV3DUNetSpatioTemporalConditionModel"  # the port's class name
    assert cfg["projection_class_embeddings_input_dim"] == 5 * cfg["addition_time_embed_dim"]
    loaded = SV3DGenerator.from_pretrained(tmp_path, device="cpu", steps=2)
    assert type(loaded.unet) is sv3d_unet_class() and loaded.identity()["source"] == str(tmp_path)
    assert loaded.license.startswith("Stability AI Non-Commercial Community License")  # the real weights' licence
    for a, b in ((loaded.unet, gen.unet), (loaded.vae, gen.vae), (loaded.image_encoder, gen.image_encoder)):
        sa, sb = a.state_dict(), b.state_dict()
        assert set(sa) == set(sb) and all(torch.equal(sa[k], sb[k]) for k in sa)
    el, az = sv3d_orbit(20.0)
    # same weights; loaded modules may pick other attention kernels (~1e-4 after x sqrt(1 + 700^2))
    assert torch.allclose(loaded.sample(view.image, el, az), gen.sample(view.image, el, az), atol=1e-3)


def test_incomplete_folder_error(tmp_path):
    with pytest.raises(ValueError, match="does not exist"):
        SV3DGenerator.from_pretrained(tmp_path / "nowhere")
    (tmp_path / "unet").mkdir()
    (tmp_path / "unet" / "config.json").write_text("{}")
    with pytest.raises(ValueError) as err:
        SV3DGenerator.from_pretrained(tmp_path)
    msg = str(err.value)
    assert "not a complete diffusers-format SV3D_p folder" in msg and "generator.path=DIR" in msg
    assert all(s in msg for s in ("vae/config.json", "image_encoder/config.json", "unet/ weights"))


# -- configs ---------------------------------------------------------------------------------------
@pytest.mark.parametrize("name,target", [("sv3d", SV3DGenerator.from_pretrained), ("sv3d_tiny_random", SV3DGenerator.random)])
def test_configs_name_their_loader_and_folder(name, target):
    # that every other value is a parameter and equals its signature default: tests/core/test_config_defaults.py
    node = OmegaConf.load(CONFIGS / f"{name}.yaml")
    root = OmegaConf.create({"seed": 0, "weights_dir": "weights", "generator": node})
    cfg = OmegaConf.to_container(root, resolve=True)["generator"]
    assert cfg.pop("_target_") == f"gen2sm.generators.sv3d.SV3DGenerator.{target.__name__}"
    if name == "sv3d":
        assert cfg.pop("path") == "weights/sv3d_p"


def test_the_real_p1_unet_config_is_accepted():
    """The [P1] converter's config (projection 1280 = 5 x 256, cross 1024, heads 5/10/20/20), built on the meta device."""
    cls = sv3d_unet_class()
    with torch.device("meta"):
        unet = cls(sample_size=72, in_channels=8, out_channels=4, addition_time_embed_dim=256, projection_class_embeddings_input_dim=1280,
                   cross_attention_dim=1024, num_attention_heads=(5, 10, 20, 20), num_frames=21)
    assert unet.add_embedding.linear_1.in_features == 1280 and unet.time_embedding.linear_2.out_features == 1280
    ids = camera_ids(*sv3d_orbit(10.0)).float()[None].expand(2, -1, -1)
    assert unet.camera_embedding(ids).shape == (42, 1280)
    emb = unet.frame_embedding(torch.tensor([1.6], device="meta"), ids.to("meta"), torch.empty(2, 21, 8, 72, 72, device="meta"))
    assert emb.shape == (42, 1280)
    vae = types.SimpleNamespace(config=types.SimpleNamespace(latent_channels=4))
    enc = types.SimpleNamespace(config=types.SimpleNamespace(projection_dim=1024))
    check_components(unet, vae, enc)
