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
    edm_scheduler,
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


def _reference_forward(unet, sample, timestep, context, ids):
    """Reference: the stock spatio-temporal forward written out with the per-frame embedding as every block's temb."""
    batch, frames = sample.shape[:2]
    emb = unet.frame_embedding(timestep, ids, sample)
    context = context.repeat_interleave(frames, dim=0)
    h = unet.conv_in(sample.flatten(0, 1))
    indicator = torch.zeros(batch, frames, dtype=h.dtype)
    res = (h,)
    for block in unet.down_blocks:
        kw = {"encoder_hidden_states": context} if getattr(block, "has_cross_attention", False) else {}
        h, r = block(hidden_states=h, temb=emb, image_only_indicator=indicator, **kw)
        res += r
    h = unet.mid_block(hidden_states=h, temb=emb, encoder_hidden_states=context, image_only_indicator=indicator)
    for block in unet.up_blocks:
        r, res = res[-len(block.resnets):], res[:-len(block.resnets)]
        kw = {"encoder_hidden_states": context} if getattr(block, "has_cross_attention", False) else {}
        h = block(hidden_states=h, temb=emb, res_hidden_states_tuple=r, image_only_indicator=indicator, **kw)
    h = unet.conv_out(unet.conv_act(unet.conv_norm_out(h)))
    return h.reshape(batch, frames, *h.shape[1:])


def test_forward_equals_the_written_out_forward_and_leaves_no_hooks(gen):
    """The stock forward with the per-frame temb swapped in = the forward written out with it (fp32, atol 1e-6)."""
    unet = gen.unet
    sample, context = _inputs(unet, batch=2)
    ids = torch.stack([camera_ids(*sv3d_orbit(10.0)), camera_ids(*sv3d_orbit(-5.0))]).float()
    blocks = [*unet.down_blocks, unet.mid_block, *unet.up_blocks]
    with torch.no_grad():
        for t in (torch.tensor([0.7]), torch.tensor(0.7), 0.7):
            ours = unet(sample, t, encoder_hidden_states=context, added_time_ids=ids).sample
            ref = _reference_forward(unet, sample, t, context, ids)
            assert ours.shape == (2, 21, 4, 8, 8) and (ours - ref).abs().max().item() <= 1e-6
            assert not any(b._forward_pre_hooks for b in blocks)  # the swap lasts one call
        out = unet(sample, 0.7, encoder_hidden_states=context, added_time_ids=ids, return_dict=False)
        assert isinstance(out, tuple) and torch.equal(out[0], ours)
        with pytest.raises(ValueError, match="added_time_ids"):
            unet(sample, 0.7, encoder_hidden_states=context, added_time_ids=ids[:, :5])
    assert not any(b._forward_pre_hooks for b in blocks)


def test_forward_refuses_a_stock_forward_it_does_not_fit(gen, monkeypatch):
    """A stock forward that passes a block its temb positionally, or skips a block, is refused, not silently wrong."""
    from diffusers import UNetSpatioTemporalConditionModel

    unet = gen.unet
    sample, context = _inputs(unet)
    ids = camera_ids(*sv3d_orbit(10.0)).float()[None]
    blocks = [*unet.down_blocks, unet.mid_block, *unet.up_blocks]

    def positional(self, sample, timestep, encoder_hidden_states, added_time_ids, return_dict=True):
        return self.down_blocks[1](sample.flatten(0, 1), None)

    def skipping(self, sample, timestep, encoder_hidden_states, added_time_ids, return_dict=True):
        return (sample,)

    for fake, match in ((positional, "was not given temb"), (skipping, "blocks got the per-frame embedding")):
        monkeypatch.setattr(UNetSpatioTemporalConditionModel, "forward", fake)
        with pytest.raises(RuntimeError, match=match), torch.no_grad():
            unet(sample, 0.7, encoder_hidden_states=context, added_time_ids=ids)
        assert not any(b._forward_pre_hooks for b in blocks)


# -- sampler ---------------------------------------------------------------------------------------
def _edm_sigmas(steps, sigma_min=0.002, sigma_max=700.0, rho=7.0):
    """Reference: sgm's EDMDiscretization with append_zero, in float64."""
    ramp = torch.linspace(0.0, 1.0, steps, dtype=torch.float64)
    lo, hi = sigma_min ** (1 / rho), sigma_max ** (1 / rho)
    return torch.cat([(hi + ramp * (lo - hi)) ** rho, torch.zeros(1, dtype=torch.float64)])


def _edm_v_scalings(sigma):
    """Reference: sgm's VScalingWithEDMcNoise, ``(c_skip, c_out, c_in, c_noise)`` in float64."""
    s = torch.as_tensor(sigma, dtype=torch.float64)
    return 1.0 / (s ** 2 + 1.0), -s / torch.sqrt(s ** 2 + 1.0), 1.0 / torch.sqrt(s ** 2 + 1.0), 0.25 * torch.log(s)


def test_scheduler_preconditioning_is_sgms_v_scaling():
    """EDMEulerScheduler with sigma_data 1, v-prediction: sgm's c_skip, c_out, c_in and c_noise (float32, rtol 1e-6)."""
    sched = edm_scheduler()
    assert _edm_v_scalings(1.0)[1].item() == pytest.approx(-1 / math.sqrt(2))
    x, f = torch.randn(7, dtype=torch.float64), torch.randn(7, dtype=torch.float64)
    for sigma in (0.002, 0.5, 1.0, 3.0, 700.0):
        c_skip, c_out, c_in, c_noise = _edm_v_scalings(sigma)
        s32 = torch.tensor(sigma, dtype=torch.float32)
        assert torch.allclose(sched.precondition_outputs(x.float(), f.float(), s32).double(), c_skip * x + c_out * f,
                              rtol=1e-6, atol=1e-6)
        assert torch.allclose(sched.precondition_inputs(x.float(), s32).double(), c_in * x, rtol=1e-6)
        assert sched.precondition_noise(s32).double().item() == pytest.approx(c_noise.item(), rel=1e-6, abs=1e-7)
    # v-prediction: with F = the true v of the VP-normalised input, D(x, sigma) is exactly x0
    g = torch.Generator().manual_seed(0)
    x0, eps = torch.randn(5, generator=g, dtype=torch.float64), torch.randn(5, generator=g, dtype=torch.float64)
    for sigma in (0.002, 0.5, 3.0, 700.0):
        c_skip, c_out, c_in, _ = _edm_v_scalings(sigma)
        alpha, s = 1 / math.sqrt(1 + sigma ** 2), sigma / math.sqrt(1 + sigma ** 2)
        v = alpha * eps - s * x0
        assert torch.allclose(c_skip * (x0 + sigma * eps) + c_out * v, x0, atol=1e-9)


def test_scheduler_sigmas_are_sgms_karras_schedule():
    """The scheduler's sigmas and timesteps: sgm's EDM discretisation and c_noise (float32: rtol 1e-6 of float64)."""
    for steps in (1, 2, 25, 50):
        sched = edm_scheduler(steps)
        ref = _edm_sigmas(steps)
        assert sched.sigmas.shape == (steps + 1,) and sched.sigmas[-1].item() == 0.0
        assert torch.allclose(sched.sigmas.double(), ref, rtol=1e-6, atol=0.0)
        assert torch.allclose(sched.timesteps.double(), _edm_v_scalings(ref[:-1])[3], rtol=1e-6, atol=1e-6)
        assert float(sched.init_noise_sigma) == math.sqrt(1 + 700.0 ** 2)
    s = _edm_sigmas(50)
    roots = s[:-1] ** (1 / 7)
    steps = roots[1:] - roots[:-1]
    assert torch.allclose(steps, steps[:1].expand_as(steps), atol=1e-12)  # rho-7 spacing: sigma^(1/7) linear
    assert bool((s[1:] < s[:-1]).all()) and s[0].item() == pytest.approx(700.0) and s[-2].item() == pytest.approx(0.002)


def test_sigmas_agree_with_diffusers_svd_scheduler():
    """[D1]: EulerDiscreteScheduler with SVD's config has the same Karras sigmas, t = c_noise and init noise."""
    from diffusers import EulerDiscreteScheduler

    sched = EulerDiscreteScheduler(
        num_train_timesteps=1000, beta_start=0.00085, beta_end=0.012, beta_schedule="scaled_linear", prediction_type="v_prediction",
        interpolation_type="linear", use_karras_sigmas=True, sigma_min=0.002, sigma_max=700.0, timestep_spacing="leading",
        timestep_type="continuous", steps_offset=1,
    )
    sched.set_timesteps(25)
    ours = edm_scheduler(25)
    assert torch.allclose(sched.sigmas.double(), ours.sigmas.double(), rtol=1e-5)
    assert torch.allclose(sched.timesteps.double(), ours.timesteps.double(), atol=1e-5)
    assert float(sched.init_noise_sigma) == pytest.approx(float(ours.init_noise_sigma), rel=1e-6)


def test_scheduler_step_is_sgms_euler_step():
    """step(F, t, x) = x + (sigma_next - sigma) (x - D) / sigma, D = c_skip x + c_out F (churn 0): float32 rounding of x."""
    sched = edm_scheduler(4)
    g = torch.Generator().manual_seed(4)
    x = torch.randn(3, 4, 8, 8, generator=g) * float(sched.init_noise_sigma)
    sigmas = _edm_sigmas(4)
    for i, t in enumerate(sched.timesteps):
        f = torch.randn(3, 4, 8, 8, generator=g)
        c_skip, c_out, _, _ = _edm_v_scalings(sigmas[i])
        den = c_skip * x.double() + c_out * f.double()
        ref = x.double() + (sigmas[i + 1] - sigmas[i]) * (x.double() - den) / sigmas[i]
        sched.scale_model_input(x, t)
        tol = 8 * torch.finfo(torch.float32).eps * float(x.abs().max())  # a few ulps of |x| (about 2000 at sigma 700)
        x = sched.step(f, t, x).prev_sample
        assert (x.double() - ref).abs().max().item() <= tol, i
    assert x.dtype == torch.float32


def test_triangle_guidance_values():
    g = triangle_guidance(21, 2.5, 1.0)
    assert g.shape == (21,)
    assert (g[0].item(), g[10].item(), g[20].item()) == pytest.approx((1.0, 2.5, 1.0))
    assert g[5].item() == pytest.approx(1.75) and torch.allclose(g, g.flip(0))
    assert bool((g >= 1.0).all() and (g <= 2.5).all())


def test_guided_prediction_combines_per_frame(gen, monkeypatch):
    """F_u + scale_f (F_c - F_u) per frame: here F_u = 0, F_c = 1; the input is passed as it is (already c_in x)."""
    frames = 21
    seen = []

    def fake(sample, t, encoder_hidden_states, added_time_ids):
        seen.append((sample.clone(), t.clone()))
        out = torch.zeros(2, frames, 4, *sample.shape[-2:])
        out[1] = 1.0
        return types.SimpleNamespace(sample=out)

    monkeypatch.setattr(gen.unet, "forward", fake)
    x = torch.randn(frames, 4, 8, 8)
    cond = {"crossattn": torch.ones(1, 1, 32), "concat": torch.ones(1, 4, 8, 8)}
    scale = triangle_guidance()
    v = gen.guided_prediction(x, torch.tensor(0.3), cond, camera_ids(*sv3d_orbit(0.0)), scale)
    assert torch.allclose(v, scale.float().view(-1, 1, 1, 1).expand_as(v), atol=1e-6)
    assert torch.equal(seen[0][0][1, :, :4], x) and seen[0][1].shape == (1,) and seen[0][1].item() == pytest.approx(0.3)
    # guiding F is guiding D = c_skip x + c_out F: the same c_skip x and c_out in both rows
    c_skip, c_out, _, _ = (float(c) for c in _edm_v_scalings(2.0))
    f_u, f_c, s_f = torch.randn(5), torch.randn(5), 2.5
    d_u, d_c = c_skip * x.flatten()[:5] + c_out * f_u, c_skip * x.flatten()[:5] + c_out * f_c
    assert torch.allclose(d_u + s_f * (d_c - d_u), c_skip * x.flatten()[:5] + c_out * (f_u + s_f * (f_c - f_u)), atol=1e-6)


def _reference_sample(gen, image, el, az):
    """Reference: SV3D's sampler written out (float64 sigmas and scalings, D guided, Euler), as sgm runs it."""
    g = torch.Generator().manual_seed(gen.seed)
    x_in = gen.model_input(image)
    cond = gen.condition(x_in, g)
    ids = camera_ids(el, az, gen.cond_aug)
    scale = triangle_guidance(21, gen.guidance_max, gen.guidance_min).float().view(-1, 1, 1, 1)
    sigmas = _edm_sigmas(gen.steps)
    x = torch.randn(21, 4, 8, 8, generator=g) * math.sqrt(1.0 + float(sigmas[0]) ** 2)
    concat = cond["concat"].expand(21, -1, -1, -1)
    context = torch.cat([torch.zeros_like(cond["crossattn"]), cond["crossattn"]])
    for i in range(gen.steps):
        s, s_next = float(sigmas[i]), float(sigmas[i + 1])
        c_skip, c_out, c_in, c_noise = (float(c) for c in _edm_v_scalings(s))
        sample = torch.stack([torch.cat([c_in * x, torch.zeros_like(concat)], 1), torch.cat([c_in * x, concat], 1)])
        with torch.no_grad():
            out = gen.unet(sample, torch.tensor([c_noise]), encoder_hidden_states=context,
                           added_time_ids=ids.float()[None].expand(2, -1, -1)).sample
        den = c_skip * x[None] + c_out * out
        den = den[0] + scale * (den[1] - den[0])
        x = x + (s_next - s) * (x - den) / s
    with torch.no_grad():
        return ((gen.vae.decode(x / LATENT_SCALE).sample + 1.0) / 2.0).clamp(0.0, 1.0)


@pytest.mark.parametrize("steps,atol", [(2, 1e-3), (4, 1e-4)])
def test_sampler_equals_the_reference_sampler(gen, view, steps, atol):
    """The scheduler-driven sampler = the written-out one, to float32 rounding of the sigma-700 latent (|x| ~ 2000:
    its ulp, 1.2e-4, reaches the frames through the one Euler step to sigma 0.002 when steps = 2)."""
    other = SV3DGenerator(gen.unet, gen.vae, gen.image_encoder, steps=steps, seed=3)
    el, az = sv3d_orbit(15.0)
    got, ref = other.sample(view.image, el, az), _reference_sample(other, view.image, el, az)
    assert got.shape == ref.shape == (21, 3, 32, 32)
    assert (got - ref).abs().max().item() < atol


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


def _reference_clip_input(x, size):
    """Reference: kornia's antialiased bicubic resize written out (separable Gaussian, reflect padding), then CLIP's mean/std."""
    out = x
    for axis, n in ((-2, x.shape[-2]), (-1, x.shape[-1])):
        sigma = max((n / size - 1.0) / 2.0, 0.001)
        k = int(max(4.0 * sigma, 3.0))
        k += (k + 1) % 2
        taps = torch.arange(k, dtype=x.dtype) - k // 2
        kernel = torch.exp(-(taps ** 2) / (2.0 * sigma ** 2))
        kernel = kernel / kernel.sum()
        shape, pad = ((k, 1), (0, 0, k // 2, k // 2)) if axis == -2 else ((1, k), (k // 2, k // 2, 0, 0))
        out = torch.nn.functional.conv2d(torch.nn.functional.pad(out, pad, mode="reflect"),
                                         kernel.view(1, 1, *shape).expand(3, 1, *shape), groups=3)
    out = torch.nn.functional.interpolate(out, size=(size, size), mode="bicubic", align_corners=True)
    mean = torch.tensor([0.48145466, 0.4578275, 0.40821073]).view(1, 3, 1, 1)
    std = torch.tensor([0.26862954, 0.26130258, 0.27577711]).view(1, 3, 1, 1)
    return ((out + 1.0) / 2.0 - mean) / std


@pytest.mark.parametrize("side,size", [(576, 224), (300, 224), (64, 224), (576, 64), (45, 32)])
def test_clip_input_equals_the_written_out_resize(side, size):
    """kornia's resize(antialias=True) = the blur + bicubic written out (fp32, atol 2e-6; upscaling: bit-equal)."""
    x = torch.rand(2, 3, side, side, generator=torch.Generator().manual_seed(side)) * 2 - 1
    out, ref = clip_input(x, size), _reference_clip_input(x, size)
    assert out.shape == ref.shape == (2, 3, size, size)
    assert (out - ref).abs().max().item() <= 2e-6
    if side <= size:
        assert torch.equal(out, ref)


def test_clip_constants_are_defined_once():
    from transformers.image_utils import OPENAI_CLIP_MEAN, OPENAI_CLIP_STD

    from gen2sm.backbones import zero123_io
    from gen2sm.generators import sv3d, zero123plus

    assert sv3d.CLIP_MEAN is zero123_io.CLIP_MEAN is zero123plus.CLIP_MEAN and sv3d.CLIP_STD is zero123_io.CLIP_STD
    assert list(zero123_io.CLIP_MEAN) == OPENAI_CLIP_MEAN and list(zero123_io.CLIP_STD) == OPENAI_CLIP_STD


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
    c_in = float(_edm_v_scalings(700.0)[2])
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
