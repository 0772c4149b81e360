"""Tests of gen2sm.diffusion: the Zero123 noise schedule, score timesteps and DDIM timesteps.

Known answers come from ``official-code.md`` §2.2 (schedule table) and §2.6 (stratified timesteps),
and from formulas written independently here with numpy.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from gen2sm import diffusion
from gen2sm.diffusion import (
    BETA_END,
    BETA_START,
    NUM_TRAIN_TIMESTEPS,
    add_noise,
    ddim_timesteps,
    scaled_linear_alphas_cumprod,
    stratified_timesteps,
)


def np_alphas_cumprod(beta_start=0.00085, beta_end=0.012, T=1000) -> np.ndarray:
    betas = np.linspace(math.sqrt(beta_start), math.sqrt(beta_end), T, dtype=np.float64) ** 2
    return np.cumprod(1.0 - betas)


def np_official_timesteps(M: int) -> np.ndarray:
    """``ts = np.arange(0.4, 0.43, 0.03 / M)``; ``t = long(float32(ts) * 1000)`` (§2.6)."""
    ts = np.arange(0.4, 0.43, 0.03 / M)
    return (ts.astype(np.float32) * np.float32(1000.0)).astype(np.int64)


# --------------------------------------------------------------------------------------------
# schedule
# --------------------------------------------------------------------------------------------


class TestSchedule:
    def test_constants(self):
        assert BETA_START == 0.00085 and BETA_END == 0.012 and NUM_TRAIN_TIMESTEPS == 1000

    def test_shape_dtype(self):
        ab = scaled_linear_alphas_cumprod()
        assert ab.shape == (1000,) and ab.dtype == torch.float64

    @pytest.mark.parametrize(
        "t, ab, sqrt_ab, sqrt_1mab", [(400, 0.4245, 0.6515, 0.7586), (415, 0.4007, 0.6330, 0.7742)]
    )
    def test_table_values(self, t, ab, sqrt_ab, sqrt_1mab):
        a = scaled_linear_alphas_cumprod()
        assert round(float(a[t]), 4) == ab
        assert round(math.sqrt(float(a[t])), 4) == sqrt_ab
        assert round(math.sqrt(1.0 - float(a[t])), 4) == sqrt_1mab

    def test_matches_numpy_formula(self):
        np.testing.assert_allclose(scaled_linear_alphas_cumprod().numpy(), np_alphas_cumprod(), rtol=1e-13, atol=0)

    def test_first_value_is_one_minus_beta_start(self):
        assert float(scaled_linear_alphas_cumprod()[0]) == pytest.approx(1.0 - 0.00085, abs=1e-15)

    def test_last_value(self):
        # the well-known value of SD/Zero123's schedule end: alpha_bar_999 ~ 0.0047
        assert float(scaled_linear_alphas_cumprod()[-1]) == pytest.approx(float(np_alphas_cumprod()[-1]), rel=1e-12)
        assert 0.004 < float(scaled_linear_alphas_cumprod()[-1]) < 0.0055

    def test_monotone_decreasing_in_0_1(self):
        a = scaled_linear_alphas_cumprod()
        assert (torch.diff(a) < 0).all()
        assert (a > 0).all() and (a < 1).all()

    def test_custom_arguments(self):
        a = scaled_linear_alphas_cumprod(1e-4, 0.02, 10)
        assert a.shape == (10,)
        np.testing.assert_allclose(a.numpy(), np_alphas_cumprod(1e-4, 0.02, 10), rtol=1e-13)


# --------------------------------------------------------------------------------------------
# stratified_timesteps
# --------------------------------------------------------------------------------------------


class TestStratifiedTimesteps:
    @pytest.mark.parametrize("M, expected", [(1, [400]), (2, [400, 415]), (4, [400, 407, 415, 422])])
    def test_known(self, M, expected):
        t = stratified_timesteps(M)
        assert t.tolist() == expected
        assert t.dtype == torch.int64
        assert t.shape == (M,)

    @pytest.mark.parametrize("M", list(range(1, 33)) + [48, 64, 100])
    def test_matches_official_formula(self, M):
        expected = np_official_timesteps(M)
        assert len(expected) == M
        assert stratified_timesteps(M).tolist() == expected.tolist()

    def test_numpy_integer_n(self):
        assert stratified_timesteps(np.int64(2)).tolist() == [400, 415]

    def test_in_range_and_non_decreasing(self):
        t = stratified_timesteps(16)
        assert (t >= 400).all() and (t < 430).all()
        assert (torch.diff(t) >= 0).all()

    def test_custom_range(self):
        # arange(0, 0.5, 0.125) = 0, .125, .25, .375 -> * 1000
        assert stratified_timesteps(4, (0.0, 0.5)).tolist() == [0, 125, 250, 375]
        # (0.2, 0.3) with 100 train steps: arange(0.2, 0.3, 0.05) = 0.2, 0.25 -> 20, 25
        assert stratified_timesteps(2, (0.2, 0.3), num_train_timesteps=100).tolist() == [20, 25]

    def test_full_range_stays_below_T(self):
        t = stratified_timesteps(1000, (0.0, 1.0))
        assert int(t.max()) <= 999 and int(t.min()) == 0
        assert t.shape == (1000,)

    @pytest.mark.parametrize("bad", [0, -1, 1.5, True, "2", None])
    def test_bad_n(self, bad):
        with pytest.raises(ValueError, match="positive integer"):
            stratified_timesteps(bad)

    @pytest.mark.parametrize("rng", [(0.5, 0.4), (0.4, 0.4), (-0.1, 0.2), (0.4, 1.2)])
    def test_bad_range(self, rng):
        with pytest.raises(ValueError, match="t_range"):
            stratified_timesteps(2, rng)


# --------------------------------------------------------------------------------------------
# ddim_timesteps
# --------------------------------------------------------------------------------------------


class TestDDIMTimesteps:
    def test_50(self):
        t = ddim_timesteps(50)
        assert t.dtype == torch.int64
        assert t.shape == (50,)
        assert t.tolist() == list(range(981, 0, -20))
        assert int(t[0]) == 981 and int(t[-1]) == 1

    def test_default_is_50(self):
        assert torch.equal(ddim_timesteps(), ddim_timesteps(50))

    @pytest.mark.parametrize("steps", [1, 7, 20, 25, 100, 250])
    def test_leading_plus_offset_formula(self, steps):
        # diffusers "leading" spacing with steps_offset=1
        ratio = 1000 // steps
        expected = (np.arange(0, steps) * ratio)[::-1] + 1
        assert ddim_timesteps(steps).tolist() == expected.tolist()

    def test_offset_zero(self):
        assert ddim_timesteps(4, offset=0).tolist() == [750, 500, 250, 0]

    def test_too_many_steps_are_refused_not_clamped(self):
        with pytest.raises(ValueError, match="exceed"):
            ddim_timesteps(1000)  # 999 * 1 + offset 1 = 1000 is not a training timestep
        t = ddim_timesteps(999)
        assert len(set(t.tolist())) == 999 and int(t.max()) == 999 and int(t.min()) == 1

    @pytest.mark.parametrize("bad", [0, -5, 1001, 2.0, True, "50"])
    def test_bad_steps(self, bad):
        with pytest.raises(ValueError, match="steps"):
            ddim_timesteps(bad)


# --------------------------------------------------------------------------------------------
# add_noise
# --------------------------------------------------------------------------------------------


class TestAddNoise:
    def test_matches_formula_per_row(self):
        ab = scaled_linear_alphas_cumprod()
        g = torch.Generator().manual_seed(0)
        x0 = torch.randn(3, 4, 8, 8, generator=g, dtype=torch.float64)
        eps = torch.randn(3, 4, 8, 8, generator=g, dtype=torch.float64)
        t = torch.tensor([400, 415, 10])
        out = add_noise(x0, eps, t, ab)
        ab_np = np_alphas_cumprod()
        expected = np.stack(
            [math.sqrt(ab_np[ti]) * x0[i].numpy() + math.sqrt(1 - ab_np[ti]) * eps[i].numpy() for i, ti in enumerate([400, 415, 10])]
        )
        np.testing.assert_allclose(out.numpy(), expected, rtol=1e-12, atol=1e-12)
        assert out.shape == x0.shape

    def test_known_coefficients_at_400(self):
        ab = scaled_linear_alphas_cumprod()
        x0 = torch.ones(1, 4, 2, 2)
        zero = torch.zeros(1, 4, 2, 2)
        t = torch.tensor([400])
        assert float(add_noise(x0, zero, t, ab)[0, 0, 0, 0]) == pytest.approx(0.6515, abs=5e-5)
        assert float(add_noise(zero, x0, t, ab)[0, 0, 0, 0]) == pytest.approx(0.7586, abs=5e-5)

    def test_dtype(self):
        ab = scaled_linear_alphas_cumprod()
        t = torch.tensor([400, 415])
        x32 = torch.randn(2, 4, 4, 4)
        assert add_noise(x32, torch.randn_like(x32), t, ab).dtype == torch.float32
        x64 = x32.double()
        assert add_noise(x64, torch.randn_like(x64), t, ab).dtype == torch.float64
        x16 = x32.half()
        assert add_noise(x16, torch.randn_like(x16), t, ab).dtype == torch.float32
        xbf = x32.bfloat16()
        assert add_noise(xbf, torch.randn_like(xbf), t, ab).dtype == torch.float32

    def test_float32_close_to_float64(self):
        ab = scaled_linear_alphas_cumprod()
        t = torch.tensor([400, 415])
        x = torch.randn(2, 4, 4, 4, dtype=torch.float64)
        e = torch.randn(2, 4, 4, 4, dtype=torch.float64)
        torch.testing.assert_close(add_noise(x.float(), e.float(), t, ab).double(), add_noise(x, e, t, ab), atol=1e-6, rtol=1e-6)

    def test_shape_2d_latents(self):
        ab = scaled_linear_alphas_cumprod()
        x = torch.randn(5, 3)
        out = add_noise(x, torch.zeros_like(x), torch.arange(5) * 100, ab)
        expected = x * torch.tensor([math.sqrt(float(ab[i * 100])) for i in range(5)])[:, None]
        torch.testing.assert_close(out, expected)

    def test_gradient_flows_to_x0_and_noise(self):
        ab = scaled_linear_alphas_cumprod()
        x0 = torch.randn(2, 4, 3, 3, requires_grad=True)
        eps = torch.randn(2, 4, 3, 3, requires_grad=True)
        t = torch.tensor([400, 415])
        add_noise(x0, eps, t, ab).sum().backward()
        exp_x = torch.tensor([math.sqrt(float(ab[400])), math.sqrt(float(ab[415]))], dtype=torch.float32)
        exp_e = torch.tensor([math.sqrt(1 - float(ab[400])), math.sqrt(1 - float(ab[415]))], dtype=torch.float32)
        torch.testing.assert_close(x0.grad, exp_x.view(2, 1, 1, 1).expand_as(x0))
        torch.testing.assert_close(eps.grad, exp_e.view(2, 1, 1, 1).expand_as(eps))

    def test_gradcheck(self):
        ab = scaled_linear_alphas_cumprod()
        x0 = torch.randn(2, 3, dtype=torch.float64, requires_grad=True)
        eps = torch.randn(2, 3, dtype=torch.float64, requires_grad=True)
        t = torch.tensor([400, 999])
        assert torch.autograd.gradcheck(lambda a, b: add_noise(a, b, t, ab), (x0, eps))

    def test_does_not_modify_inputs(self):
        ab = scaled_linear_alphas_cumprod()
        x0 = torch.randn(2, 4)
        eps = torch.randn(2, 4)
        x0c, epsc, abc = x0.clone(), eps.clone(), ab.clone()
        add_noise(x0, eps, torch.tensor([1, 2]), ab)
        assert torch.equal(x0, x0c) and torch.equal(eps, epsc) and torch.equal(ab, abc)


def test_all_exports_exist():
    for name in diffusion.__all__:
        assert hasattr(diffusion, name), name
