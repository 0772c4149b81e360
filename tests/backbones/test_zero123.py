"""Zero123 backbone: every convention of backbones.md §6 as a known-answer test on tiny fixtures.

Fixtures are built and saved by the tests themselves (seeded, into tmp_path); no weights are
committed and nothing is downloaded.
"""

import json
import math
import time

import pytest
import torch

from gen2sm.backbones.zero123 import (
    CLIP_MEAN,
    CLIP_STD,
    SCALE_FACTOR,
    Zero123Backbone,
    camera_embedding,
    clip_preprocess,
    random_components,
)
from gen2sm.backbones.zero123_io import load_zero123_components, save_zero123
from gen2sm.generators import BackboneGenerator
from gen2sm.images import load_view
from gen2sm.scores import TwoSideScore


@pytest.fixture(scope="module")
def components():
    return random_components("tiny", seed=0)


@pytest.fixture(scope="module")
def model(components):
    return Zero123Backbone.from_components(*components)


@pytest.fixture(scope="module")
def folder(tmp_path_factory, components):
    return save_zero123(tmp_path_factory.mktemp("z") / "cc", *components, layout="cc_projection", info={"ema": False})


def images(n=2, seed=0):
    g = torch.Generator().manual_seed(seed)
    x = torch.ones(n, 3, 256, 256)
    x[:, :, 60:200, 80:180] = torch.rand(n, 3, 140, 100, generator=g)
    return x


# -- schedule and sampler ---------------------------------------------------------------------------
def test_schedule_is_rebuilt_from_constants(model):
    ab = model.alphas_cumprod
    assert round(float(ab[400]), 4) == 0.4245 and round(float(ab[415]), 4) == 0.4007
    sched = model.scheduler()
    assert (sched.config.beta_start, sched.config.beta_end, sched.config.beta_schedule) == (0.00085, 0.012, "scaled_linear")
    assert torch.allclose(sched.alphas_cumprod.double(), ab, atol=1e-6)


def test_ddim_timesteps_981_to_1(model):
    sched = model.scheduler()
    sched.set_timesteps(50)
    t = sched.timesteps.tolist()
    assert len(t) == 50 and t[0] == 981 and t[-1] == 1 and all(a - b == 20 for a, b in zip(t, t[1:]))


# -- camera embedding -------------------------------------------------------------------------------
def test_camera_embedding_signs_and_units():
    d_el, d_az, d_r = torch.tensor([math.radians(10.0)]), torch.tensor([math.radians(30.0)]), torch.tensor([0.2])
    T = camera_embedding(d_el, d_az, d_r)
    # Zero123: [delta polar, sin, cos, delta r] with polar = 90 - elevation: a higher target has negative delta polar
    assert T.tolist()[0] == pytest.approx([-math.radians(10.0), 0.5, math.sqrt(3) / 2, 0.2], abs=1e-6)
    assert T.dtype == torch.float32 and T.shape == (1, 4)
    # units are radians: 90 degrees of azimuth is sin = 1
    assert camera_embedding(torch.zeros(1), torch.tensor([math.pi / 2]), torch.zeros(1))[0, 1] == pytest.approx(1.0)
    # the reverse direction (Gen2SM's pose2 = [-p0, 2*pi - p1, -p2]) is the embedding of the negated delta
    rev = camera_embedding(-d_el, -d_az, -d_r)
    gen2sm_pose2 = torch.tensor([math.radians(10.0), math.sin(2 * math.pi - math.radians(30.0)), math.cos(2 * math.pi - math.radians(30.0)), -0.2])
    assert torch.allclose(rev[0], gen2sm_pose2.float(), atol=1e-6)


def test_stable_zero123_uses_the_condition_polar_angle():
    T = camera_embedding(torch.tensor([0.1]), torch.tensor([0.2]), torch.tensor([0.5]), torch.tensor([math.radians(30.0)]), "stable_zero123")
    assert float(T[0, 3]) == pytest.approx(math.radians(60.0), abs=1e-6)  # pi/2 - elevation of the condition
    assert float(T[0, 0]) == pytest.approx(-0.1, abs=1e-7)
    with pytest.raises(ValueError, match="absolute elevation"):
        camera_embedding(torch.zeros(1), torch.zeros(1), torch.zeros(1), None, "stable_zero123")
    with pytest.raises(ValueError, match="flavor"):
        camera_embedding(torch.zeros(1), torch.zeros(1), torch.zeros(1), None, "zero124")


def test_camera_embedding_for_views_from_below():
    # condition 20 degrees below the equator, target 50 below: the polar angle (from +z) grows by 30 degrees
    d_el, cond = torch.tensor([math.radians(-50.0 - -20.0)]), torch.tensor([math.radians(-20.0)])
    T = camera_embedding(d_el, torch.zeros(1), torch.zeros(1))
    assert float(T[0, 0]) == pytest.approx(math.radians(30.0), abs=1e-6)
    S = camera_embedding(d_el, torch.zeros(1), torch.zeros(1), cond, "stable_zero123")
    assert float(S[0, 3]) == pytest.approx(math.radians(110.0), abs=1e-6)  # polar 90 - (-20) of the condition
    # from below to above, through the equator: the polar delta is the negative elevation delta, whatever the signs
    up = camera_embedding(torch.tensor([math.radians(40.0 - -10.0)]), torch.zeros(1), torch.zeros(1))
    assert float(up[0, 0]) == pytest.approx(-math.radians(50.0), abs=1e-6)


# -- conditioning -----------------------------------------------------------------------------------
def test_clip_preprocess_is_the_tensor_path():
    kornia = pytest.importorskip("kornia")
    x = images(1) * 2 - 1
    got = clip_preprocess(x)
    ref = kornia.geometry.transform.resize(x, (224, 224), interpolation="bicubic", align_corners=True, antialias=False)
    ref = ((ref + 1) / 2 - torch.tensor(CLIP_MEAN).view(1, 3, 1, 1)) / torch.tensor(CLIP_STD).view(1, 3, 1, 1)
    assert got.shape == (1, 3, 224, 224) and torch.allclose(got, ref, atol=1e-5)
    assert CLIP_MEAN == (0.48145466, 0.4578275, 0.40821073) and CLIP_STD == (0.26862954, 0.26130258, 0.27577711)


def test_concat_is_the_unscaled_mode_and_the_target_a_scaled_sample(model, monkeypatch):
    mean = torch.full((2, 4, 32, 32), 3.0)
    std = torch.full((2, 4, 32, 32), 0.5)

    class Dist:
        def __init__(self):
            self.mean, self.std = mean, std

        def mode(self):
            return self.mean

    class Out:
        latent_dist = Dist()

    monkeypatch.setattr(model.vae, "encode", lambda x: Out())
    cond = model.encode(images())
    assert torch.equal(cond["concat"], mean)  # unscaled posterior mode
    assert cond["clip"].shape == (2, 1, 768)
    x0 = model.encode_target(images(), torch.Generator().manual_seed(7))
    eps = torch.randn(2, 4, 32, 32, generator=torch.Generator().manual_seed(7))
    assert torch.allclose(x0, SCALE_FACTOR * (mean + std * eps), atol=1e-6)  # scaled, seeded sample


def test_unconditional_branch_is_zero_and_guidance_combines(model, monkeypatch):
    calls = []
    real = model.unet.forward

    def spy(sample, timestep, encoder_hidden_states=None, **kw):
        calls.append((sample.clone(), encoder_hidden_states.clone()))
        return real(sample, timestep, encoder_hidden_states=encoder_hidden_states, **kw)

    monkeypatch.setattr(model.unet, "forward", spy)
    cond = model.encode(images(1))
    x_t, t = torch.randn(1, 4, 32, 32), torch.tensor([400])
    z = torch.zeros(1)
    eps1 = model.predict_noise(x_t, t, cond, z + 0.1, z + 0.3, z)
    assert len(calls) == 1  # guidance 1: the conditional branch only
    expected_ctx = model.projection(torch.cat([cond["clip"], camera_embedding(z + 0.1, z + 0.3, z)[:, None]], -1))
    assert torch.allclose(calls[0][1], expected_ctx, atol=1e-6)
    assert torch.equal(calls[0][0][:, 4:], cond["concat"]) and torch.equal(calls[0][0][:, :4], x_t)
    calls.clear()
    eps3 = model.predict_noise(x_t, t, cond, z + 0.1, z + 0.3, z, guidance=3.0)
    assert len(calls) == 1  # both branches in one doubled batch: [unconditional, conditional]
    (in_u, in_c), (ctx_u, ctx_c) = calls[0][0].chunk(2), calls[0][1].chunk(2)
    assert torch.equal(in_c[:, 4:], cond["concat"]) and torch.allclose(ctx_c, expected_ctx, atol=1e-6)
    assert torch.count_nonzero(ctx_u) == 0 and torch.count_nonzero(in_u[:, 4:]) == 0  # zero context and zero c_concat
    eps_u = real(in_u, t, encoder_hidden_states=ctx_u).sample
    assert torch.allclose(eps3, eps_u + 3.0 * (eps1 - eps_u), atol=1e-5)


def test_gradient_reaches_the_pose_and_outputs_are_float32(model):
    cond = model.encode(images(1))
    d = torch.tensor([0.2], requires_grad=True)
    eps = model.predict_noise(torch.randn(1, 4, 32, 32), torch.tensor([400]), cond, d, d, torch.zeros(1))
    (g,) = torch.autograd.grad(eps.pow(2).mean(), d)
    assert eps.dtype == torch.float32 and float(g.abs()) > 0


def test_bfloat16_model_keeps_float32_score_arithmetic():
    bb = Zero123Backbone.random("tiny", seed=1, dtype=torch.bfloat16)
    assert bb.dtype == torch.bfloat16 and bb.identity()["dtype"] == "bfloat16"
    cond = bb.encode(images(1))
    assert cond["concat"].dtype == torch.bfloat16
    eps = bb.predict_noise(torch.randn(1, 4, 32, 32), torch.tensor([400]), cond, torch.zeros(1), torch.zeros(1), torch.zeros(1))
    x0 = bb.encode_target(images(1), torch.Generator().manual_seed(0))
    assert eps.dtype == torch.float32 and x0.dtype == torch.float32


def test_max_rows_chunks_the_unet_calls(components):
    bb = Zero123Backbone.from_components(*components, max_rows=2)
    full = Zero123Backbone.from_components(*components)
    cond = full.encode(images(1)).select(torch.zeros(5, dtype=torch.int64))
    x_t, t, d = torch.randn(5, 4, 32, 32), torch.full((5,), 407), torch.linspace(-1, 1, 5)
    assert torch.allclose(bb.predict_noise(x_t, t, cond, d, d, d), full.predict_noise(x_t, t, cond, d, d, d), atol=1e-5)


# -- generation ----------------------------------------------------------------------------------------
def test_generate_is_seeded_and_in_unit_range(model):
    cond = model.encode(images(1)).select(torch.zeros(3, dtype=torch.int64))
    d = torch.tensor([0.0, 0.3, -0.3])
    run = lambda seed, eta=1.0: model.generate(cond, d, d, torch.zeros(3), steps=3, eta=eta, batch_size=2, generator=torch.Generator().manual_seed(seed))
    a, b, c = run(0), run(0), run(1)
    assert a.images.shape == (3, 3, 256, 256) and len(a.meta) == 3
    assert 0.0 <= float(a.images.min()) and float(a.images.max()) <= 1.0
    assert torch.equal(a.images, b.images) and not torch.equal(a.images, c.images)
    # eta = 0 is deterministic given the initial latents: the same seed gives the same images
    assert torch.equal(run(5, eta=0.0).images, run(5, eta=0.0).images)


# -- residual plumbing ------------------------------------------------------------------------------
def test_two_side_residual_is_zero_for_a_stub_unet_that_returns_the_true_noise(components):
    bb = Zero123Backbone.from_components(*components)
    score = TwoSideScore(generator=BackboneGenerator(n_views=4, generation={"steps": 2}), n_samples=2)
    ref, query = load_view(images(1, 0)[0], elevation=30.0), load_view(images(1, 1)[0])
    state = score.prepare_reference(bb, ref, 30.0)
    f = score.objective(bb, state, query)
    noise_of = {int(t): f.noise[j] for j, t in enumerate(f.timesteps)}

    class Stub(torch.nn.Module):
        config = bb.unet.config

        def forward(self, sample, timestep, encoder_hidden_states=None):
            eps = torch.stack([noise_of[int(t)] for t in timestep])
            return type("Out", (), {"sample": eps + 0.0 * encoder_hidden_states.sum()})()

    bb.unet = Stub()
    loss = f(torch.tensor([10.0, 50.0]), torch.tensor([0.0, 123.0]))
    assert torch.count_nonzero(loss) == 0


def test_two_side_score_end_to_end_on_the_tiny_model(model):
    score = TwoSideScore(generator=BackboneGenerator(n_views=4, generation={"steps": 2}), n_samples=2, chunk_rows=5)
    ref, query = load_view(images(1, 0)[0], elevation=30.0), load_view(images(1, 1)[0])
    state = score.prepare_reference(model, ref, 30.0)
    assert state.tensors["views.image"].shape == (4, 3, 256, 256)
    assert state.tensors["views.cond.clip"].shape == (4, 1, 768) and state.tensors["views.x0"].shape == (4, 4, 32, 32)
    f = score.objective(model, state, query)
    el, az = torch.tensor([20.0, 40.0]), torch.tensor([10.0, 200.0])
    loss = f(el, az)
    assert loss.shape == (2,) and torch.isfinite(loss).all()
    assert torch.equal(loss, score.objective(model, state, query)(el, az))  # deterministic
    state2 = score.prepare_reference(model, ref, 30.0)
    assert torch.equal(state2.tensors["views.image"], state.tensors["views.image"])
    _, g_el, g_az, g_dr = f.value_and_grad(el[:1], az[:1])
    assert float(g_el.abs()) > 0 and float(g_az.abs()) > 0 and float(g_dr.abs()) > 0


# -- loading -------------------------------------------------------------------------------------------
def _same_outputs(a, b):
    x = images(1)
    ca, cb = a.encode(x), b.encode(x)
    assert torch.allclose(ca["clip"], cb["clip"], atol=1e-6) and torch.allclose(ca["concat"], cb["concat"], atol=1e-6)
    args = (torch.randn(1, 4, 32, 32, generator=torch.Generator().manual_seed(3)), torch.tensor([400]))
    d = torch.tensor([0.3])
    assert torch.allclose(a.predict_noise(*args, ca, d, d, d), b.predict_noise(*args, cb, d, d, d), atol=1e-6)


@pytest.mark.parametrize("layout, safe", [("cc_projection", True), ("clip_camera_projection", True), ("cc_projection", False)])
def test_both_hub_layouts_and_bin_files_load(tmp_path, components, model, layout, safe):
    root = save_zero123(tmp_path / "m", *components, layout=layout, safe_serialization=safe)
    (root / "model_index.json").write_text("{not json")  # a model_index it cannot use is ignored
    ext = ".safetensors" if safe else ".bin"
    assert (root / layout / f"diffusion_pytorch_model{ext}").is_file()
    loaded = Zero123Backbone.from_pretrained(root)
    _same_outputs(model, loaded)
    assert loaded.info["projection_layout"] == layout


def test_weight_variants(tmp_path, components, model):
    root = save_zero123(tmp_path / "v", *components, variant="fp16")
    assert (root / "unet" / "diffusion_pytorch_model.fp16.safetensors").is_file()
    _same_outputs(model, Zero123Backbone.from_pretrained(root, variant="fp16"))
    with pytest.raises(ValueError):
        Zero123Backbone.from_pretrained(root)  # no default-variant files there


def test_gradient_checkpointing_gives_the_same_gradient(components):
    plain = Zero123Backbone.from_components(*components)
    ckpt = Zero123Backbone.from_components(*components, gradient_checkpointing=True)
    assert ckpt.unet.is_gradient_checkpointing
    cond = plain.encode(images(1))
    x_t = torch.randn(2, 4, 32, 32, generator=torch.Generator().manual_seed(0))
    grads = []
    for bb in (plain, ckpt):
        d = torch.tensor([0.1, -0.2], requires_grad=True)
        eps = bb.predict_noise(x_t, torch.tensor([400, 415]), cond.select(torch.tensor([0, 0])), d, d, torch.zeros(2))
        grads.append(torch.autograd.grad(eps.pow(2).mean(), d)[0])
    plain.unet.disable_gradient_checkpointing()
    assert torch.allclose(grads[0], grads[1], atol=1e-6) and float(grads[0].abs().sum()) > 0


def test_dtype_and_flavor_are_passed_to_every_component(folder):
    bb = Zero123Backbone.from_pretrained(folder, flavor="stable_zero123", dtype="bf16")
    assert {p.dtype for m in (bb.unet, bb.vae, bb.image_encoder, bb.projection) for p in m.parameters()} == {torch.bfloat16}
    assert bb.capabilities.pose_signature == "relative+condition_elevation"
    assert "non-commercial" in bb.capabilities.license
    assert bb.identity()["ema"] is False


def test_a_bad_scheduler_is_refused(tmp_path, components):
    root = save_zero123(tmp_path / "bad", *components)
    cfg = json.loads((root / "scheduler" / "scheduler_config.json").read_text())
    cfg.update(beta_start=0.02, beta_end=0.085)  # the diffusers conversion-script bug
    (root / "scheduler" / "scheduler_config.json").write_text(json.dumps(cfg))
    with pytest.raises(ValueError, match="(?s)scheduler.*beta_start=0.02.*beta_end=0.085"):
        Zero123Backbone.from_pretrained(root)


def test_missing_and_mismatched_components_are_named(tmp_path, components):
    import shutil

    root = save_zero123(tmp_path / "a", *components)
    shutil.rmtree(root / "vae")
    with pytest.raises(ValueError, match="vae: .*config.json is missing"):
        load_zero123_components(root)
    root = save_zero123(tmp_path / "b", *components)
    shutil.rmtree(root / "cc_projection")
    with pytest.raises(ValueError, match="camera projection: neither"):
        load_zero123_components(root)
    unet, vae, enc, _ = components
    with pytest.raises(ValueError, match="camera projection: out_features 512 != unet cross_attention_dim 768"):
        Zero123Backbone.from_components(unet, vae, enc, torch.nn.Linear(772, 512))
    with pytest.raises(ValueError, match="camera projection: in_features 770"):
        Zero123Backbone.from_components(unet, vae, enc, torch.nn.Linear(770, 768))
    with pytest.raises(ValueError, match="flavor"):
        Zero123Backbone.from_components(*components, flavor="sv3d")


def test_a_hub_id_without_a_cached_copy_fails_at_once():
    start = time.perf_counter()
    with pytest.raises(ValueError, match="(?s)no cached copy.*huggingface-cli download.*gen2sm convert"):
        Zero123Backbone.from_pretrained("kxic/zero123-xl-nonexistent-test")
    assert time.perf_counter() - start < 10.0  # HF_HUB_OFFLINE: no network retries
    with pytest.raises(ValueError, match="does not exist.*gen2sm convert"):
        Zero123Backbone.from_pretrained("/nonexistent/zero123")


def test_zero123_xl_configuration_builds_the_859_5M_unet_on_the_meta_device():
    from diffusers import UNet2DConditionModel
    from diffusers.loaders.single_file_utils import (
        create_unet_diffusers_config_from_ldm,
    )

    from gen2sm.backbones.convert import ZERO123_LDM_CONFIG

    # the configuration the converter derives from the original YAML (Zero123 = Zero123-XL = Stable Zero123)
    cfg = create_unet_diffusers_config_from_ldm(
        ZERO123_LDM_CONFIG, {"model.diffusion_model.input_blocks.0.0.weight": torch.empty(320, 8, 3, 3, device="meta")}
    )
    cfg["sample_size"] = 32
    with torch.device("meta"):
        unet = UNet2DConditionModel(**cfg)
        real_unet = random_components("real")[0]  # the benchmarks' random real-size model
    n = sum(p.numel() for p in unet.parameters())
    assert round(n / 1e6, 1) == 859.5
    assert sum(p.numel() for p in real_unet.parameters()) == n
    assert unet.config.in_channels == 8 and unet.config.out_channels == 4 and unet.config.cross_attention_dim == 768
    assert list(unet.config.block_out_channels) == [320, 640, 1280, 1280] and unet.config.attention_head_dim == 8


def test_cli_estimate_with_a_zero123_xl_folder(folder, tmp_path, capsys):
    """The README's path: `gen2sm estimate ref.png query.png backbone=zero123_xl backbone.path=DIR`."""
    from PIL import Image

    from gen2sm.cli import main

    for i, name in enumerate(("ref.png", "query.png")):
        Image.fromarray((images(1, i)[0].permute(1, 2, 0).numpy() * 255).astype("uint8")).save(tmp_path / name)
    fast = ["--config", "light", "n_views=2", "generator.generation.steps=2", "--quiet"]
    rc = main(["estimate", str(tmp_path / "ref.png"), str(tmp_path / "query.png"), "--ref-elevation", "30", "--json",
               "backbone=zero123_xl", f"backbone.path={folder}", "backbone.device=cpu", *fast])
    assert rc == 0
    out = json.loads(capsys.readouterr().out)
    assert len(out["rotation"]) == 3 and out["rows"] > 0
    rc = main(["estimate", str(tmp_path / "ref.png"), str(tmp_path / "query.png"), "--ref-elevation", "30",
               "backbone=zero123_xl", f"weights_dir={tmp_path}", *fast])
    assert rc == 2
    assert "zero123-xl' does not exist" in capsys.readouterr().err
