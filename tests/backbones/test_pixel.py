"""PixelBackbone, gen2sm's own pixel-space class: built directly and loaded by every route."""

import pytest
import torch
from _tiny import small_unet, tiny_folder

from gen2sm.backbones.auto import load_backbone
from gen2sm.backbones.camera import camera_embedding
from gen2sm.backbones.pathways import pathway_input, plucker_rays
from gen2sm.backbones.pixel import PixelBackbone
from gen2sm.backbones.zero123 import Zero123Backbone
from gen2sm.backbones.zero123_io import is_pixel_folder, load_zero123_components
from gen2sm.backbones.shipped import SHIPPED_SCHEDULER_CONFIG, load_shipped

PATHWAYS = ("camera_rays", "camera_warp", "camera_film")


def _model(seed=0, **kw):
    return PixelBackbone(small_unet(seed), pathways=PATHWAYS, scheduler_config=SHIPPED_SCHEDULER_CONFIG, **kw)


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
        PixelBackbone(small_unet(), pathways=("plucker",), scheduler_config=SHIPPED_SCHEDULER_CONFIG)
    with pytest.raises(ValueError, match="prediction_type"):
        PixelBackbone(small_unet(), pathways=PATHWAYS, scheduler_config={**SHIPPED_SCHEDULER_CONFIG, "prediction_type": "sample"})


def test_folders_load_as_pixel_models_by_every_route(tmp_path):
    folder = tiny_folder(tmp_path)
    assert is_pixel_folder(folder) and not is_pixel_folder(tmp_path / "nothing")
    direct = PixelBackbone.from_pretrained(folder)
    assert type(direct) is PixelBackbone and direct.pathways == ("camera_film", "camera_rays", "camera_warp")
    assert type(load_shipped(folder)) is PixelBackbone and type(load_backbone(folder)) is PixelBackbone
    with pytest.raises(ValueError, match="PixelBackbone.from_pretrained"):
        Zero123Backbone.from_pretrained(folder)  # a Zero123 loader refuses gen2sm's own models, naming the right one
    with pytest.raises(ValueError, match="pixel-space model"):
        load_zero123_components(folder)
    x_t, t, img, de, da, dr, ce = _inputs(2)
    with torch.no_grad():
        assert torch.equal(direct.predict_noise(x_t, t, direct.encode(img), de, da, dr, ce),
                           load_shipped(folder).predict_noise(x_t, t, direct.encode(img), de, da, dr, ce))


def test_pathway_input_takes_the_viewpoint():
    x_t, _, concat, de, da, dr, ce = _inputs()
    inp, labels = pathway_input(x_t, concat, de, da, dr, PATHWAYS, cond_elevation=ce)
    assert inp.shape == (3, 16, 16, 16)
    torch.testing.assert_close(inp[:, 6:12], plucker_rays(de, da, dr, 16, cond_elevation=ce))
    torch.testing.assert_close(labels, camera_embedding(de, da, dr))  # FiLM label: Zero123's camera vector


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
