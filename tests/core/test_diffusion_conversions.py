"""The noise arithmetic's one home: v and epsilon conversions, the exact-denoiser noise, the Zero123 DDIM settings."""

import json

import pytest
import torch

from gen2sm.backbones.shipped import shipped_scheduler
from gen2sm.diffusion import (
    ZERO123_DDIM_CONFIG,
    ZERO123_SCHEDULE_KEYS,
    add_noise,
    ddim_scheduler,
    ddim_timesteps,
    epsilon_from_x0,
    scaled_linear_alphas_cumprod,
    to_epsilon,
    v_target,
)


@pytest.mark.parametrize("alphas", [scaled_linear_alphas_cumprod(), shipped_scheduler().alphas_cumprod.double()])
def test_v_round_trips_to_the_added_noise(alphas):
    g = torch.Generator().manual_seed(0)
    x0, eps = torch.randn(4, 3, 2, 2, generator=g), torch.randn(4, 3, 2, 2, generator=g)
    t = torch.tensor([0, 250, 600, 950])
    x_t = add_noise(x0, eps, t, alphas)
    v = v_target(x0, eps, t, alphas)
    ab = alphas[t].float().view(-1, 1, 1, 1)
    torch.testing.assert_close(v, ab.sqrt() * eps - (1 - ab).sqrt() * x0)  # v = sqrt(ab) eps - sqrt(1 - ab) x0
    torch.testing.assert_close(to_epsilon(v, x_t, t, alphas, "v_prediction"), eps, atol=1e-5, rtol=0)
    assert to_epsilon(eps, x_t, t, alphas, "epsilon") is not None and torch.equal(to_epsilon(eps, x_t, t, alphas, "epsilon"), eps)
    torch.testing.assert_close(epsilon_from_x0(x_t, x0, t, alphas), eps, atol=1e-4, rtol=0)
    with pytest.raises(ValueError, match="prediction_type"):
        to_epsilon(v, x_t, t, alphas, "sample")


def test_the_zero123_ddim_settings_are_one_dict_and_reproduce_981_to_1():
    s = ddim_scheduler()
    s.set_timesteps(50)
    assert s.timesteps.tolist() == ddim_timesteps(50).tolist()
    assert s.timesteps.tolist()[:2] == [981, 961] and s.timesteps.tolist()[-1] == 1
    assert {k: s.config[k] for k in ZERO123_SCHEDULE_KEYS} == {k: ZERO123_DDIM_CONFIG[k] for k in ZERO123_SCHEDULE_KEYS}
    torch.testing.assert_close(s.alphas_cumprod.double(), scaled_linear_alphas_cumprod(), atol=1e-6, rtol=0)
    with pytest.raises(ValueError, match="prediction_type"):
        ddim_scheduler({**ZERO123_DDIM_CONFIG, "prediction_type": "sample"})


def test_zero123_folders_get_exactly_these_settings(tmp_path):
    from gen2sm.backbones.zero123 import Zero123Backbone, random_components
    from gen2sm.backbones.zero123_io import check_scheduler, save_zero123

    root = save_zero123(tmp_path / "z", *random_components("tiny"))
    written = json.loads((root / "scheduler" / "scheduler_config.json").read_text())
    assert written == {"_class_name": "DDIMScheduler", **ZERO123_DDIM_CONFIG}
    check_scheduler(root)
    assert Zero123Backbone.from_pretrained(root).scheduler().config["timestep_spacing"] == "leading"
    (root / "scheduler" / "scheduler_config.json").write_text(json.dumps({**written, "beta_schedule": "linear"}))
    with pytest.raises(ValueError, match="beta_schedule='linear'"):
        check_scheduler(root)
