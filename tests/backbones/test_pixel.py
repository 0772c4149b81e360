"""PixelBackbone, gen2sm's own pixel-space class: built directly, loaded, and the deprecated forms that lead to it."""

import warnings

import pytest
import torch
from _tiny import small_unet, tiny_folder

from gen2sm.backbones.auto import load_backbone
from gen2sm.backbones.camera import camera_embedding
from gen2sm.backbones.pathways import pathway_input, plucker_rays, unet_input
from gen2sm.backbones.pixel import PixelBackbone
from gen2sm.backbones.zero123 import Zero123Backbone
from gen2sm.backbones.zero123_io import is_pixel_folder, load_zero123_components
from gen2sm.backbones.zero123_tiny import TINY_SCHEDULER_CONFIG, load_tiny

PATHWAYS = ("camera_rays", "camera_warp", "camera_film")


def _model(seed=0, **kw):
    return PixelBackbone(small_unet(seed), pathways=PATHWAYS, scheduler_config=TINY_SCHEDULER_CONFIG, **kw)


def _inputs(n=3, seed=0):
    g = torch.Generator().manual_seed(seed)
    return (torch.randn(n, 3, 16, 16, generator=g), torch.tensor([10, 400, 900])[:n], torch.rand(n, 3, 16, 16, generator=g),
            torch.tensor([0.1, -0.3, 0.2])[:n], torch.tensor([0.5, 2.0, -1.0])[:n], torch.zeros(n), torch.tensor([0.4, 0.1, 0.0])[:n])


def test_a_pixel_model_is_its_own_class_with_the_declared_interface():
    m = _model()
    assert isinstance(m, PixelBackbone) and not isinstance(m, Zero123Backbone) and m.pixel
    caps = m.capabilities
    assert caps.latent_shape == (3, 16, 16) and caps.image_size == 16 and caps.prediction_type == "v_prediction"
    assert caps.pose_signature == "relative+condition_elevation"
    ident = m.identity()
    assert ident["class"] == "gen2sm.backbones.pixel.PixelBackbone" and "flavor" not in ident
    with pytest.raises(ValueError, match="scheduler_config"):
        PixelBackbone(small_unet(), pathways=PATHWAYS)
    with pytest.raises(ValueError, match="unknown camera pathway"):
        PixelBackbone(small_unet(), pathways=("plucker",), scheduler_config=TINY_SCHEDULER_CONFIG)
    with pytest.raises(ValueError, match="prediction_type"):
        PixelBackbone(small_unet(), pathways=PATHWAYS, scheduler_config={**TINY_SCHEDULER_CONFIG, "prediction_type": "sample"})


def test_the_deprecated_single_class_form_builds_the_same_model():
    x_t, t, img, de, da, dr, ce = _inputs()
    new = _model(seed=3)
    with pytest.warns(DeprecationWarning, match="PixelBackbone"):
        old = Zero123Backbone(small_unet(3), None, None, None, pathways=PATHWAYS, scheduler_config=TINY_SCHEDULER_CONFIG)
    assert type(old) is PixelBackbone
    with torch.no_grad():
        a = new.predict_noise(x_t, t, new.encode(img), de, da, dr, ce)
        b = old.predict_noise(x_t, t, old.encode(img), de, da, dr, ce)
    assert torch.equal(a, b)
    with pytest.warns(DeprecationWarning), pytest.raises(ValueError, match="no image_encoder"):
        Zero123Backbone(small_unet(), None, torch.nn.Identity(), None, pathways=PATHWAYS, scheduler_config=TINY_SCHEDULER_CONFIG)


def test_folders_load_as_pixel_models_by_every_route(tmp_path):
    folder = tiny_folder(tmp_path)
    assert is_pixel_folder(folder) and not is_pixel_folder(tmp_path / "nothing")
    direct = PixelBackbone.from_pretrained(folder)
    assert type(direct) is PixelBackbone and direct.pathways == ("camera_film", "camera_rays", "camera_warp")
    assert type(load_tiny(folder)) is PixelBackbone and type(load_backbone(folder)) is PixelBackbone
    with pytest.warns(DeprecationWarning, match="PixelBackbone.from_pretrained"):
        assert type(Zero123Backbone.from_pretrained(folder)) is PixelBackbone
    with pytest.raises(ValueError, match="pixel-space model"):
        load_zero123_components(folder)
    x_t, t, img, de, da, dr, ce = _inputs(2)
    with torch.no_grad():
        assert torch.equal(direct.predict_noise(x_t, t, direct.encode(img), de, da, dr, ce),
                           load_tiny(folder).predict_noise(x_t, t, direct.encode(img), de, da, dr, ce))


def test_pathway_input_takes_the_viewpoint_and_the_deprecated_vector_form_agrees():
    x_t, _, concat, de, da, dr, ce = _inputs()
    inp, labels = pathway_input(x_t, concat, de, da, dr, PATHWAYS, cond_elevation=ce)
    assert inp.shape == (3, 16, 16, 16)
    torch.testing.assert_close(inp[:, 6:12], plucker_rays(de, da, dr, 16, cond_elevation=ce))
    torch.testing.assert_close(labels, camera_embedding(de, da, dr))  # FiLM label: Zero123's camera vector
    with pytest.warns(DeprecationWarning, match="pathway_input"):
        old, old_labels = unet_input(x_t, concat, camera_embedding(de, da, dr), PATHWAYS, cond_elevation=ce)
    torch.testing.assert_close(old, inp, atol=1e-5, rtol=0)  # atan2(sin, cos) round trip: float rounding only
    torch.testing.assert_close(old_labels, labels)


def test_generation_is_seeded_and_guidance_doubles_the_batch():
    m = _model()
    cond = m.encode(torch.rand(1, 3, 16, 16)).select(torch.zeros(2, dtype=torch.int64))
    args = (torch.zeros(2), torch.tensor([0.5, 1.5]), torch.zeros(2))
    a = m.generate(cond, *args, steps=3, generator=torch.Generator().manual_seed(4), cond_elevation=torch.tensor([0.3]))
    b = m.generate(cond, *args, steps=3, generator=torch.Generator().manual_seed(4), cond_elevation=torch.tensor([0.3]))
    assert torch.equal(a.images, b.images) and bool(torch.isfinite(a.images).all())
    seen = []
    forward = m.unet.forward

    def spy(inp, t, encoder_hidden_states=None, class_labels=None):
        seen.append(inp.shape[0])
        return forward(inp, t, encoder_hidden_states=encoder_hidden_states, class_labels=class_labels)

    m.unet.forward = spy
    m.generate(cond, *args, steps=2, guidance=1.0, cond_elevation=torch.zeros(2))
    m.generate(cond, *args, steps=2, guidance=2.5, cond_elevation=torch.zeros(2))
    assert seen == [2, 2, 4, 4]


def test_no_deprecation_warning_on_the_new_paths(tmp_path):
    folder = tiny_folder(tmp_path)
    with warnings.catch_warnings():
        warnings.simplefilter("error", DeprecationWarning)
        m = load_tiny(folder)
        x_t, t, img, de, da, dr, ce = _inputs(1)
        m.predict_noise(x_t, t, m.encode(img), de, da, dr, ce)
        m.generate(m.encode(img), de, da, dr, steps=2, cond_elevation=ce)
