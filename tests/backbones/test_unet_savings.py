"""The exact UNet savings of gen2sm.backbones.unet_savings and the GPU-path options of Zero123Backbone.

Every saving must equal diffusers' own ``unet(...)`` within 1e-5 (relative max abs), outputs and
gradients with respect to the camera deltas; with the default options on a CPU the backbone must
call diffusers' UNet exactly as before (bit-identical).
"""

import copy
import itertools
import shutil

import pytest
import torch
import torch.nn.functional as F

from gen2sm.backbones.base import Condition
from gen2sm.backbones.unet_savings import check_supported, dedupe_rows, single_token_bias, unet_forward
from gen2sm.backbones.zero123 import Zero123Backbone, random_components
from gen2sm.diffusion import to_epsilon
from gen2sm.scores.denoising import mse_row_loss

TOL = 1e-5


def rel(a: torch.Tensor, b: torch.Tensor) -> float:
    """Relative max abs difference of ``a`` to ``b``."""
    return float((a.double() - b.double()).abs().max() / b.double().abs().max().clamp_min(1e-30))


@pytest.fixture(scope="module")
def components():
    return random_components("tiny", seed=0)


@pytest.fixture(scope="module")
def components64(components):
    return tuple(copy.deepcopy(m).double() for m in components)


def rows(dtype=torch.float32, seed=1, n=6):
    """Six rows (or the first ``n``): 0/3 and 1/4 share (x_t, t, c_concat) but not the camera; 2 and 5 are unique."""
    g = torch.Generator().manual_seed(seed)
    x = torch.randn(6, 4, 32, 32, generator=g)
    x[3], x[4] = x[0], x[1]
    t = torch.tensor([500, 400, 300, 500, 400, 650])
    cond = Condition({"clip": torch.randn(3, 1, 768, generator=g), "concat": torch.randn(3, 4, 32, 32, generator=g)})
    cond = Condition({k: v.to(dtype) for k, v in cond.tensors.items()}).select(torch.tensor([0, 1, 2, 0, 1, 2]))
    d_el = (0.3 * torch.randn(6, generator=g))[:n].requires_grad_(True)
    d_az = torch.randn(6, generator=g)[:n].requires_grad_(True)
    return x[:n], t[:n], cond.select(torch.arange(n)), d_el, d_az, torch.zeros(n)


def noise_and_grads(bb, x, t, cond, d_el, d_az, d_r, **kw):
    out = bb.predict_noise(x, t, cond, d_el, d_az, d_r, **kw)
    g = torch.autograd.grad(out.pow(2).sum(), [d_el, d_az])
    return out.detach(), g


OPTIONS = [dict(zip(("single_token_attention", "share_prefix", "channels_last"), v))
           for v in itertools.product([False, True], repeat=3) if any(v)]


# -- default path -----------------------------------------------------------------------------------
def test_default_path_is_diffusers_call(components, monkeypatch):
    bb = Zero123Backbone.from_components(*components)
    assert bb.unet_options["single_token_attention"] == "auto" and not any(bb.savings().values())
    calls = []
    monkeypatch.setattr("gen2sm.backbones.zero123.unet_forward", lambda *a, **k: calls.append(1))
    x, t, cond, d_el, d_az, d_r = rows()
    with torch.no_grad():
        out = bb.predict_noise(x, t, cond, d_el, d_az, d_r)
        emb = bb.camera_embedding(d_el, d_az, d_r)
        ref = bb.unet(torch.cat([x, cond["concat"]], 1), t, encoder_hidden_states=bb.context(cond["clip"], emb)).sample
    assert not calls and torch.equal(out, to_epsilon(ref, x, t, bb.alphas_cumprod, "epsilon"))


def test_forward_equals_unet_without_savings(components):
    unet = components[0]
    g = torch.Generator().manual_seed(2)
    s, c = torch.randn(3, 8, 32, 32, generator=g), torch.randn(3, 1, 768, generator=g)
    t = torch.tensor([10, 500, 999])
    with torch.no_grad():
        assert torch.equal(unet_forward(unet, s, t, c), unet(s, t, encoder_hidden_states=c).sample)
        # a scalar timestep broadcasts as in diffusers
        assert torch.equal(unet_forward(unet, s, torch.tensor(500), c), unet(s, 500, encoder_hidden_states=c).sample)


# -- every combination: outputs and gradients -----------------------------------------------------------
@pytest.fixture(scope="module")
def references(components, components64):
    """The plain diffusers path's noise and camera gradients of :func:`rows`, float32 and float64."""
    out = {}
    for comps, dtype in ((components, torch.float32), (components64, torch.float64)):
        base = Zero123Backbone.from_components(*comps, single_token_attention=False)
        out[dtype] = noise_and_grads(base, *rows(dtype))
    return out


@pytest.mark.parametrize("opts", OPTIONS, ids=lambda o: "+".join(k for k, v in o.items() if v))
def test_savings_equal_outputs_and_gradients(components, components64, references, opts):
    for comps, dtype in ((components, torch.float32), (components64, torch.float64)):
        x, t, cond, d_el, d_az, d_r = rows(dtype)
        ref, gref = references[dtype]
        bb = Zero123Backbone.from_components(*comps, **opts)
        try:
            assert bb.savings() == {**opts, "compile": False}
            out, g = noise_and_grads(bb, x, t, cond, d_el, d_az, d_r)
        finally:
            bb.configure(channels_last=False)  # the components are shared by the tests
        assert rel(out, ref) < TOL, (dtype, rel(out, ref))
        # float64 pins the algebra (1e-5 with a margin of 10^6); float32 shows the rounding
        assert rel(g[0], gref[0]) < (TOL if dtype == torch.float64 else 5 * TOL)
        assert rel(g[1], gref[1]) < (TOL if dtype == torch.float64 else 5 * TOL)
        assert all(v.abs().sum() > 0 for v in g)  # the camera gradient flows


def test_savings_with_gradient_checkpointing_and_guidance(components, references):
    x, t, cond, d_el, d_az, d_r = rows()
    base = Zero123Backbone.from_components(*components, single_token_attention=False)
    ref, gref = references[torch.float32]
    comps = random_components("tiny", seed=0)  # own copy: checkpointing is a UNet flag
    bb = Zero123Backbone.from_components(*comps, gradient_checkpointing=True, single_token_attention=True, share_prefix=True)
    out, g = noise_and_grads(bb, x, t, cond, d_el, d_az, d_r)
    assert rel(out, ref) < TOL and rel(g[0], gref[0]) < 5 * TOL and rel(g[1], gref[1]) < 5 * TOL
    # classifier-free guidance doubles the batch with zero c_concat rows: they must not share with the conditional ones
    with torch.no_grad():
        ref3 = base.predict_noise(x, t, cond, d_el, d_az, d_r, guidance=3.0)
        out3 = bb.predict_noise(x, t, cond, d_el, d_az, d_r, guidance=3.0)
    assert rel(out3, ref3) < TOL


def test_generate_with_savings(components):
    cond = Condition({"clip": torch.randn(2, 1, 768), "concat": torch.randn(2, 4, 32, 32)})
    d = torch.tensor([0.2, -0.4])
    kw = dict(steps=2, generator=None, eta=0.0, initial_noise=torch.randn(2, 4, 32, 32))
    base = Zero123Backbone.from_components(*components).generate(cond, d, d, torch.zeros(2), **kw).images
    bb = Zero123Backbone.from_components(*components, single_token_attention=True, share_prefix=True)
    assert (bb.generate(cond, d, d, torch.zeros(2), **kw).images - base).abs().max() < 1e-4


# -- prefix sharing: dedupe and groups ------------------------------------------------------------------
def test_dedupe_rows_exact():
    g = torch.Generator().manual_seed(0)
    s = torch.randn(5, 8, 4, 4, generator=g)
    s[2], s[4] = s[0], s[1]
    t = torch.tensor([1, 2, 1, 3, 2])
    first, inv = dedupe_rows(s, t)
    assert torch.equal(s[first][inv], s) and torch.equal(t[first][inv], t) and first.numel() == 3
    assert dedupe_rows(s, torch.tensor([1, 2, 9, 3, 8])) is None  # a different timestep: nothing shared
    z = torch.stack([torch.zeros(1, 2, 2), -torch.zeros(1, 2, 2)])
    assert dedupe_rows(z, torch.zeros(2, dtype=torch.int64)) is None  # bit equality: -0.0 is not shared
    sb = s.to(torch.bfloat16)
    first, inv = dedupe_rows(sb, t)
    assert torch.equal(sb[first][inv], sb)


def test_groups_index(components):
    x, t, cond, d_el, d_az, d_r = rows()
    bb = Zero123Backbone.from_components(*components, share_prefix=True)
    with torch.no_grad():
        found = bb.predict_noise(x, t, cond, d_el, d_az, d_r)
        given = bb.predict_noise(x, t, cond, d_el, d_az, d_r, groups=torch.tensor([0, 1, 2, 0, 1, 3]))
        assert torch.equal(found, given)
        with pytest.raises(ValueError, match="groups joins rows"):
            bb.predict_noise(x, t, cond, d_el, d_az, d_r, groups=torch.tensor([0, 1, 2, 0, 1, 2]))  # rows 2 and 5 differ in t
        with pytest.raises(ValueError, match="groups must be"):
            bb.predict_noise(x, t, cond, d_el, d_az, d_r, groups=torch.tensor([0, 1]))
        off = Zero123Backbone.from_components(*components)  # without share_prefix groups are ignored
        assert torch.equal(off.predict_noise(x, t, cond, d_el, d_az, d_r, groups=torch.zeros(6, dtype=torch.int64)),
                           off.predict_noise(x, t, cond, d_el, d_az, d_r))


# -- single-token attention -------------------------------------------------------------------------------
def test_single_token_bias_is_the_attention(components):
    attn = components[0].down_blocks[0].attentions[0].transformer_blocks[0].attn2
    h, c = torch.randn(2, 64, attn.query_dim), torch.randn(2, 1, 768)
    with torch.no_grad():
        assert rel((single_token_bias(attn, c) + torch.zeros_like(h)), attn(h, encoder_hidden_states=c)) < 1e-6
    with pytest.raises(ValueError, match="one token"):
        single_token_bias(attn, torch.randn(2, 2, 768))


def test_attention_is_sdpa(components, monkeypatch):
    """diffusers runs every attention through AttnProcessor2_0, i.e. F.scaled_dot_product_attention."""
    unet = components[0]
    assert {type(p).__name__ for p in unet.attn_processors.values()} == {"AttnProcessor2_0"}
    calls = []
    sdpa = F.scaled_dot_product_attention
    monkeypatch.setattr(F, "scaled_dot_product_attention", lambda *a, **k: calls.append(1) or sdpa(*a, **k))
    with torch.no_grad():
        unet(torch.randn(1, 8, 32, 32), torch.tensor([1]), encoder_hidden_states=torch.randn(1, 1, 768))
    n_attn = len(unet.attn_processors)
    assert len(calls) == n_attn
    calls.clear()
    with torch.no_grad():  # the single-token path skips the cross-attention's SDPA: half of them
        unet_forward(unet, torch.randn(1, 8, 32, 32), torch.tensor([1]), torch.randn(1, 1, 768), single_token=True)
    assert len(calls) == n_attn // 2


# -- options and their errors -----------------------------------------------------------------------------
@pytest.mark.parametrize("kw, match", [
    (dict(single_token_attention="yes"), "single_token_attention"),
    (dict(share_prefix=1), "share_prefix"),
    (dict(channels_last="no"), "channels_last"),
    (dict(compile="fast"), "compile must be"),
    (dict(compile={"mode": "fastest"}), "compile mode"),
    (dict(compile={"fullgraph": True, "cache": 1}), "not torch.compile options"),
])
def test_bad_options(components, kw, match):
    with pytest.raises(ValueError, match=match):
        Zero123Backbone.from_components(*components, **kw)


def test_unsupported_unet_is_refused():
    from diffusers import UNet2DConditionModel

    unet = UNet2DConditionModel(
        sample_size=8, in_channels=8, out_channels=4, layers_per_block=1, block_out_channels=(8, 16),
        down_block_types=("CrossAttnDownBlock2D", "DownBlock2D"), up_block_types=("UpBlock2D", "CrossAttnUpBlock2D"),
        cross_attention_dim=16, attention_head_dim=4, norm_num_groups=4, num_class_embeds=3,
    )
    with pytest.raises(ValueError, match="class embeddings"):
        check_supported(unet)
    with pytest.raises(ValueError, match="UNet2DConditionModel"):
        check_supported(torch.nn.Linear(2, 2))


def test_auto_is_cpu_off_cuda_on(components, monkeypatch):
    bb = Zero123Backbone.from_components(*components)
    assert bb.savings()["single_token_attention"] is False  # the tests run on a CPU
    monkeypatch.setattr(Zero123Backbone, "device", property(lambda self: torch.device("cuda")))
    assert bb.savings()["single_token_attention"] is True
    assert Zero123Backbone.from_components(*components, single_token_attention=False).savings()["single_token_attention"] is False


# -- dtypes -------------------------------------------------------------------------------------------------
def test_bfloat16_smoke_and_float32_residuals(components):
    comps = (copy.deepcopy(components[0]).to(torch.bfloat16), *components[1:3], copy.deepcopy(components[3]).to(torch.bfloat16))
    x, t, cond, d_el, d_az, d_r = rows(torch.bfloat16, n=4)  # rows 0 and 3 share their input
    base = Zero123Backbone.from_components(*comps, single_token_attention=False)
    bb = Zero123Backbone.from_components(*comps, single_token_attention=True, share_prefix=True)
    assert bb.dtype == torch.bfloat16 and bb.unet.dtype == torch.bfloat16
    with torch.no_grad():
        ref = base.predict_noise(x, t, cond, d_el, d_az, d_r)
    out, g = noise_and_grads(bb, x, t, cond, d_el, d_az, d_r)
    # predict_noise returns float32 (to_epsilon casts); the UNet itself ran in bf16
    assert out.dtype == torch.float32 and ref.dtype == torch.float32 and g[1].dtype == torch.float32
    assert rel(out, ref) < 2e-2 and torch.isfinite(g[1]).all()
    # the engine's residual arithmetic is float32: DenoiserObjective._chunk computes pred.float() - eps.float()
    # and mse_row_loss squares and averages in float32, whatever the model dtype
    eps = torch.randn_like(x)
    loss = mse_row_loss(out.to(torch.bfloat16) - eps.to(torch.bfloat16))
    assert loss.dtype == torch.float32
    assert mse_row_loss(out - eps).dtype == torch.float32


# -- compile ------------------------------------------------------------------------------------------------
def test_compile_traces_the_savings_forward(components):
    """torch.compile (dynamo with the eager backend: no C++ compiler needed) runs both paths and keeps the values."""
    x, t, cond, d_el, d_az, d_r = rows(n=4)
    with torch.no_grad():
        ref = Zero123Backbone.from_components(*components).predict_noise(x, t, cond, d_el, d_az, d_r)
        bb = Zero123Backbone.from_components(*components, compile={"backend": "eager"}, share_prefix=True, single_token_attention=True)
        assert bb.savings()["compile"]
        assert rel(bb.predict_noise(x, t, cond, d_el, d_az, d_r), ref) < TOL


def test_compile_runs_gradient_calls_eager(components, references, monkeypatch):
    """Calls that need gradients bypass the compiled function unless compile says grad=True."""
    compiled = []
    monkeypatch.setattr(torch, "compile", lambda fn, **kw: compiled.append(kw) or fn)
    x, t, cond, d_el, d_az, d_r = rows()
    bb = Zero123Backbone.from_components(*components, compile={"mode": "max-autotune"}, share_prefix=True)
    out, g = noise_and_grads(bb, x, t, cond, d_el, d_az, d_r)
    assert not compiled  # the gradient call ran eager
    with torch.no_grad():
        bb.predict_noise(x, t, cond, d_el, d_az, d_r)
    assert compiled == [{"mode": "max-autotune"}]  # gen2sm's "grad" key is not passed to torch.compile
    bb.configure(compile={"grad": True})
    noise_and_grads(bb, x, t, cond, d_el, d_az, d_r)
    assert len(compiled) == 2
    with pytest.raises(ValueError, match="compile grad"):
        bb.configure(compile={"grad": "yes"})


@pytest.mark.slow
@pytest.mark.skipif(shutil.which("g++") is None and shutil.which("c++") is None, reason="inductor needs a C++ compiler")
def test_compile_inductor(components, references):
    x, t, cond, d_el, d_az, d_r = rows()
    ref, gref = references[torch.float32]
    bb = Zero123Backbone.from_components(*components, compile=True, share_prefix=True, single_token_attention=True)
    out, g = noise_and_grads(bb, x, t, cond, d_el, d_az, d_r)  # the gradient call runs eager
    with torch.no_grad():
        out = bb.predict_noise(x, t, cond, d_el, d_az, d_r)  # compiled
    assert rel(out, ref) < TOL and rel(g[1], gref[1]) < 5 * TOL


@pytest.mark.slow
@pytest.mark.xfail(reason="torch 2.13 inductor on a CPU: the compiled UNet's gradient wrt the context is 6-11 % off "
                          "(forward within 1e-6; eager and aot_eager exact)", strict=False)
@pytest.mark.skipif(shutil.which("g++") is None and shutil.which("c++") is None, reason="inductor needs a C++ compiler")
def test_compile_inductor_gradients(components, references):
    x, t, cond, d_el, d_az, d_r = rows()
    ref, gref = references[torch.float32]
    bb = Zero123Backbone.from_components(*components, compile={"grad": True})
    out, g = noise_and_grads(bb, x, t, cond, d_el, d_az, d_r)
    assert rel(out, ref) < TOL and rel(g[0], gref[0]) < 5 * TOL and rel(g[1], gref[1]) < 5 * TOL


# -- the real-size UNet ---------------------------------------------------------------------------------------
@pytest.mark.slow
def test_real_size_savings_equal():
    torch.set_num_threads(max(1, torch.get_num_threads()))
    unet = random_components("real", seed=0)[0]
    g = torch.Generator().manual_seed(0)
    s = torch.randn(3, 8, 32, 32, generator=g)
    s[2] = s[0]
    t = torch.tensor([400, 420, 400])
    c0 = torch.randn(3, 1, 768, generator=g)
    with torch.no_grad():
        ref = unet(s, t, encoder_hidden_states=c0).sample
        for single, share in ((True, False), (False, True), (True, True)):
            out = unet_forward(unet, s, t, c0, single_token=single, share=dedupe_rows(s, t) if share else None)
            assert rel(out, ref) < TOL, (single, share, rel(out, ref))
    # gradients with respect to the context (the camera reaches the UNet only through it)
    c = c0.clone().requires_grad_(True)
    (gref,) = torch.autograd.grad(unet(s, t, encoder_hidden_states=c).sample.pow(2).sum(), [c])
    c = c0.clone().requires_grad_(True)
    out = unet_forward(unet, s, t, c, single_token=True, share=dedupe_rows(s, t))
    (g2,) = torch.autograd.grad(out.pow(2).sum(), [c])
    assert rel(g2, gref) < 5 * TOL
