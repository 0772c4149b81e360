"""Oracle backbone: exact residual at the truth, looked-at viewpoints, generation, gradients."""

import math

import pytest
import torch

pytest.importorskip("pyrender")

from gen2sm import load_view  # noqa: E402
from gen2sm.backbones.oracle import OracleBackbone, _fold  # noqa: E402


@pytest.fixture(scope="module")
def oracle():
    return OracleBackbone("procedural:1", resolution=32, render_size=96, lighting="flat")


def view(oracle, el, az):
    return load_view(oracle.renderer.render(el, az, 1.8))


def delta(a, b):
    """Looked-at delta from view b to view a, radians."""
    la, lb = a.meta["looked_at_viewpoint"], b.meta["looked_at_viewpoint"]
    d_az = (la["azimuth"] - lb["azimuth"] + 180.0) % 360.0 - 180.0
    return torch.tensor([math.radians(la["elevation"] - lb["elevation"])]), torch.tensor([math.radians(d_az)])


def residual(oracle, cond_view, target_view, d_el, d_az, noise, t=400):
    cond = oracle.encode(cond_view.image[None], [cond_view.meta])
    x0 = oracle.encode_target(target_view.image[None])
    tt = torch.tensor([t])
    x_t = oracle.add_noise(x0, noise, tt)
    eps = oracle.predict_noise(x_t, tt, cond, d_el, d_az, torch.zeros(1))
    return float((eps - noise).pow(2).mean())


def test_residual_vanishes_at_the_true_delta(oracle):
    ref, query = view(oracle, 30.0, 10.0), view(oracle, 45.0, 120.0)
    noise = torch.randn(1, 3, 32, 32, generator=torch.Generator().manual_seed(0))
    d_el, d_az = delta(query, ref)
    at_truth = residual(oracle, ref, query, d_el, d_az, noise)
    off = residual(oracle, ref, query, d_el + math.radians(5.0), d_az, noise)
    assert off > 1e-5  # latent scale 0.05: residuals are small in absolute terms
    assert at_truth < 0.05 * off  # zero up to the oracle's looked-at tolerance (0.25 degrees)


def test_predict_noise_is_the_posterior_mean(oracle):
    ref = view(oracle, 20.0, 0.0)
    cond = oracle.encode(ref.image[None], [ref.meta])
    x_t = torch.randn(2, 3, 32, 32)
    t = torch.tensor([400, 415])
    d = torch.tensor([0.1, -0.2])
    eps = oracle.predict_noise(x_t, t, cond.select(torch.tensor([0, 0])), d, d, torch.zeros(2))
    la = ref.meta["looked_at_viewpoint"]
    x0 = torch.stack(
        [oracle.target_latent(la["elevation"] + math.degrees(v), la["azimuth"] + math.degrees(v), 1.8) for v in d.tolist()]
    )
    ab = oracle.alphas_cumprod[t].float().view(-1, 1, 1, 1)
    assert torch.allclose(ab.sqrt() * x0 + (1 - ab).sqrt() * eps, x_t, atol=1e-5)
    assert eps.dtype == torch.float32 and eps.shape == (2, 3, 32, 32)


def test_generate_renders_at_the_requested_looked_at_viewpoints(oracle):
    ref = view(oracle, 25.0, 40.0)
    cond = oracle.encode(ref.image[None], [ref.meta]).select(torch.zeros(2, dtype=torch.int64))
    out = oracle.generate(cond, torch.tensor([math.radians(10.0), 0.0]), torch.tensor([0.0, math.radians(90.0)]), torch.zeros(2))
    assert out.images.shape == (2, 3, 256, 256) and 0.0 <= float(out.images.min()) and float(out.images.max()) <= 1.0
    la = ref.meta["looked_at_viewpoint"]
    assert out.meta[0]["looked_at_viewpoint"]["elevation"] == pytest.approx(la["elevation"] + 10.0)
    assert out.meta[1]["looked_at_viewpoint"]["azimuth"] == pytest.approx((la["azimuth"] + 90.0) % 360.0)
    # the generated image really is seen from there: its looked-at viewpoint (from the camera
    # position the oracle rendered) is within the tolerance of the request
    pos = out.meta[1]["viewpoint"]
    again = load_view(oracle.renderer.render(pos["elevation"], pos["azimuth"], pos["radius"]))
    got = again.meta["looked_at_viewpoint"]
    assert abs(got["elevation"] - la["elevation"]) < 0.3
    assert abs((got["azimuth"] - la["azimuth"] - 90.0 + 180.0) % 360.0 - 180.0) < 0.3 / math.cos(math.radians(got["elevation"]))
    assert torch.equal(again.image, out.images[1])


def test_gradient_in_the_delta_matches_the_loss_change(oracle):
    ref, query = view(oracle, 30.0, 10.0), view(oracle, 40.0, 70.0)
    noise = torch.zeros(1, 3, 32, 32)
    d_el, d_az = delta(query, ref)
    d_el = (d_el + math.radians(3.0)).requires_grad_(True)
    cond = oracle.encode(ref.image[None], [ref.meta])
    x_t = oracle.add_noise(oracle.encode_target(query.image[None]), noise, torch.tensor([400]))
    loss = (oracle.predict_noise(x_t, torch.tensor([400]), cond, d_el, d_az, torch.zeros(1)) - noise).pow(2).mean()
    (g,) = torch.autograd.grad(loss, d_el)
    assert float(g) > 0  # 3 degrees too high: lowering the elevation lowers the loss
    h = math.radians(1.0)
    lp = residual(oracle, ref, query, d_el.detach() + h, d_az, noise)
    lm = residual(oracle, ref, query, d_el.detach() - h, d_az, noise)
    assert float(g) == pytest.approx((lp - lm) / (2 * h), rel=0.3)


def test_fold_and_identity(oracle):
    assert _fold(100.0, 10.0) == pytest.approx((80.0, 190.0))
    assert _fold(-95.0, 350.0) == pytest.approx((-85.0, 170.0))
    assert _fold(30.0, 370.0) == pytest.approx((30.0, 10.0))
    assert oracle.identity()["mesh"] == "procedural:1"
    assert oracle.capabilities.test_only and oracle.capabilities.scores_arbitrary_pose


def test_needs_true_viewpoints(oracle):
    with pytest.raises(ValueError, match="true viewpoint"):
        oracle.encode(torch.ones(1, 3, 256, 256), [{}])
    with pytest.raises(ValueError, match="true viewpoint"):
        oracle.encode(torch.ones(1, 3, 256, 256))
    with pytest.raises(ValueError, match="multiple of 32"):
        oracle.encode_target(torch.ones(1, 3, 100, 100))
    with pytest.raises(ValueError, match="resolution"):
        OracleBackbone("procedural:1", resolution=2)


# -- the controlled-degradation simulation ---------------------------------------------------------
@pytest.fixture(scope="module")
def degraded():
    return OracleBackbone("procedural:1", resolution=32, render_size=96, lighting="flat", degradation=1.0, degradation_blur=1.5)


def test_degradation_weight_grows_with_the_viewpoint_change(degraded):
    w = degraded.degradation_weight(torch.tensor([0.0, 0.0, 0.0, 30.0]), torch.tensor([0.0, 0.0, 90.0, 30.0]),
                                    torch.tensor([0.0, 90.0, 0.0, 180.0]))
    torch.testing.assert_close(w, torch.tensor([0.0, 0.5, 0.5, 2 * 120.0 / 360.0]), atol=1e-4, rtol=0)
    strong = OracleBackbone.__new__(OracleBackbone)
    strong.degradation = 4.0
    assert float(OracleBackbone.degradation_weight(strong, torch.tensor([0.0]), torch.tensor([0.0]), torch.tensor([90.0]))) == 1.0


def test_full_degradation_returns_the_condition_and_none_changes_nothing(degraded):
    x0, xc = torch.rand(1, 3, 32, 32), torch.rand(1, 3, 32, 32)
    out = degraded.degrade(x0, torch.tensor([0.0]), torch.tensor([0.0]), torch.tensor([180.0]), xc)
    torch.testing.assert_close(out, xc)
    same = degraded.degrade(x0, torch.tensor([10.0]), torch.tensor([10.0]), torch.tensor([0.0]), xc)
    torch.testing.assert_close(same, x0)


def test_degraded_oracle_residual_is_zero_only_without_a_viewpoint_change(oracle, degraded):
    ref, query = view(degraded, 30.0, 10.0), view(degraded, 30.0, 130.0)
    noise = torch.randn(1, 3, 32, 32, generator=torch.Generator().manual_seed(0))
    d_el, d_az = delta(query, ref)
    assert residual(degraded, ref, query, d_el, d_az, noise) > 20 * residual(oracle, ref, query, d_el, d_az, noise)
    assert residual(degraded, ref, ref, torch.zeros(1), torch.zeros(1), noise) < 1e-6
    cond = degraded.encode(ref.image[None], [ref.meta])
    far = degraded.generate(cond, torch.zeros(1), torch.tensor([math.pi]), torch.zeros(1)).images
    exact = oracle.generate(oracle.encode(ref.image[None], [ref.meta]), torch.zeros(1), torch.tensor([math.pi]), torch.zeros(1)).images
    assert float((far - exact).abs().mean()) > 0.01  # generated views are degraded too
    assert degraded.identity()["degradation"] == 1.0 and "degradation" not in oracle.identity()


def test_degradation_settings_are_checked():
    with pytest.raises(ValueError, match="degradation"):
        OracleBackbone("procedural:1", resolution=8, render_size=32, degradation=-1.0)
