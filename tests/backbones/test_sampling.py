"""The shared classifier-free guidance and DDIM loop, with stub models."""

import pytest
import torch

from gen2sm.backbones.sampling import ddim_generate, guided_output, randn
from gen2sm.backbones.shipped import shipped_scheduler
from gen2sm.diffusion import ddim_scheduler, scaled_linear_alphas_cumprod


def test_guidance_one_is_the_conditional_branch_and_otherwise_one_doubled_batch():
    calls = []

    def output(x_t, t, inputs, unconditional):
        calls.append((x_t.shape[0], None if unconditional is None else unconditional.tolist(), inputs["c"].shape[0]))
        keep = torch.ones(x_t.shape[0]) if unconditional is None else (~unconditional).float()
        return x_t + 10.0 * keep.view(-1, 1) * inputs["c"]

    x, c = torch.zeros(2, 1), torch.ones(2, 1)
    torch.testing.assert_close(guided_output(output, x, torch.zeros(2), {"c": c, "none": None}, 1.0), 10.0 * c)
    out = guided_output(output, x, torch.zeros(2), {"c": c, "none": None}, 3.0)
    torch.testing.assert_close(out, 0.0 + 3.0 * (10.0 * c - 0.0))  # out_u + s (out_c - out_u)
    assert calls == [(2, None, 2), (4, [True, True, False, False], 4)]


def _stub(prediction):
    def denoiser(sl):
        return lambda latents, t: prediction(latents, t)
    return denoiser


def test_ddim_is_seeded_chunk_invariant_with_shared_noise_and_checks_shapes():
    ab = scaled_linear_alphas_cumprod()
    common = dict(decode=lambda z: z, scheduler=ddim_scheduler, latent_shape=(1, 2, 2), alphas_cumprod=ab,
                  device=torch.device("cpu"), dtype=torch.float32, steps=4)
    zero = _stub(lambda z, t: torch.zeros_like(z))
    a = ddim_generate(n=3, denoiser=zero, generator=torch.Generator().manual_seed(1), **common)
    b = ddim_generate(n=3, denoiser=zero, generator=torch.Generator().manual_seed(1), **common)
    assert torch.equal(a, b) and a.shape == (3, 1, 2, 2) and float(a.min()) >= 0 and float(a.max()) <= 1
    noise = torch.randn(3, 1, 2, 2)
    whole = ddim_generate(n=3, denoiser=zero, initial_noise=noise, eta=0.0, batch_size=3, **common)
    chunked = ddim_generate(n=3, denoiser=zero, initial_noise=noise, eta=0.0, batch_size=1, **common)
    torch.testing.assert_close(whole, chunked)
    with pytest.raises(ValueError, match="initial_noise must have shape"):
        ddim_generate(n=2, denoiser=zero, initial_noise=noise, **common)


def test_a_zero_terminal_snr_first_step_is_taken_deterministically():
    sched_cfg = dict(shipped_scheduler().config)
    ab = shipped_scheduler().alphas_cumprod.double()
    assert float(ab[-1]) == 0.0
    out = ddim_generate(n=2, denoiser=_stub(lambda z, t: torch.zeros_like(z)), decode=lambda z: z,
                        scheduler=lambda: ddim_scheduler(sched_cfg), latent_shape=(1, 2, 2), alphas_cumprod=ab,
                        device=torch.device("cpu"), dtype=torch.float32, steps=3, eta=1.0, generator=torch.Generator().manual_seed(0))
    assert bool(torch.isfinite(out).all())


def test_randn_draws_on_the_generator_device_in_float32():
    a = randn((2, 3), torch.Generator().manual_seed(7), torch.device("cpu"), torch.bfloat16)
    b = torch.randn((2, 3), generator=torch.Generator().manual_seed(7)).to(torch.bfloat16)
    assert a.dtype == torch.bfloat16 and torch.equal(a, b)


def test_explicit_timesteps_follow_the_original_ldm_ddim_sampler():
    """Known answer: the official code's DDIM "75" steps (LDM's uniform discretisation, written out
    here: every 13th timestep from 1, 77 of them) and its update x_prev = √ᾱ_prev x̂0 + √(1-ᾱ_prev) ε
    (η = 0; the last step to ᾱ_0), computed by hand against ddim_generate given those timesteps."""
    from gen2sm.diffusion import ldm_ddim_timesteps

    official = [1 + 13 * k for k in range(77)][::-1]
    assert ldm_ddim_timesteps(75).tolist() == official
    ab = scaled_linear_alphas_cumprod()
    seen = []

    def eps(z, t):
        seen.append(int(t[0]))
        return 0.1 * z + 0.05

    noise = torch.randn(2, 1, 2, 2, generator=torch.Generator().manual_seed(0), dtype=torch.float64)
    out = ddim_generate(n=2, denoiser=_stub(eps), decode=lambda z: 1e-3 * z, scheduler=ddim_scheduler, latent_shape=(1, 2, 2),
                        alphas_cumprod=ab, device=torch.device("cpu"), dtype=torch.float32, steps=ldm_ddim_timesteps(75),
                        eta=0.0, initial_noise=noise.float())
    assert seen == official
    x = noise.clone()
    for i, t in enumerate(official):
        a_t = float(ab[t])
        a_prev = float(ab[official[i + 1]]) if i + 1 < len(official) else float(ab[0])
        e = 0.1 * x + 0.05
        x0 = (x - (1 - a_t) ** 0.5 * e) / a_t**0.5
        x = a_prev**0.5 * x0 + (1 - a_prev) ** 0.5 * e
    torch.testing.assert_close((out.double() * 2 - 1) / 1e-3, x, rtol=1e-3, atol=1e-3)
    with pytest.raises(ValueError, match="one stride"):
        ddim_generate(n=1, denoiser=_stub(eps), decode=lambda z: z, scheduler=ddim_scheduler, latent_shape=(1, 2, 2),
                      alphas_cumprod=ab, device=torch.device("cpu"), dtype=torch.float32, steps=[900, 500, 450])
    with pytest.raises(ValueError, match=r"in \[0, 1000\)"):
        ddim_generate(n=1, denoiser=_stub(eps), decode=lambda z: z, scheduler=ddim_scheduler, latent_shape=(1, 2, 2),
                      alphas_cumprod=ab, device=torch.device("cpu"), dtype=torch.float32, steps=[1000, 500])
    with pytest.raises(ValueError, match="at most 500"):
        ldm_ddim_timesteps(999)
