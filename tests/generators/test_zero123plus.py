"""``generator=zero123plus``: known answers for every convention, the reference attention, framing, loading.

Everything runs on tiny random components (:meth:`Zero123PlusGenerator.random`); real weights are never needed.
"""

import copy
import json
import math
from pathlib import Path

import numpy as np
import pytest
import torch
from omegaconf import OmegaConf

from gen2sm import geometry
from gen2sm.generators.base import fov_intrinsics, frame_views
from gen2sm.generators.zero123plus import (
    GREY,
    LICENSE,
    ZERO123PLUS_FOV,
    ReferenceAttnProcessor,
    Zero123PlusGenerator,
    Zero123PlusPipeline,
    clip_image_processor,
    composite_on_grey,
    install_reference_attention,
    ramp_conditioning,
    random_components,
    scale_latents,
    split_tiles,
    to_unit,
    unscale_image,
    unscale_latents,
    vae_normalise,
)

CONFIGS = Path(__file__).resolve().parents[2] / "gen2sm" / "configs" / "generator"


@pytest.fixture(scope="module")
def gen():
    return Zero123PlusGenerator.random(steps=2)


@pytest.fixture(scope="module")
def view():
    from gen2sm.images import load_view

    img = np.full((120, 140, 3), 255, np.uint8)
    img[30:95, 40:110] = (200, 60, 40)
    img[50:70, 60:90] = (30, 140, 200)
    return load_view(img)


def _t(seq):
    return torch.tensor(seq, dtype=torch.float64)


# -- viewpoints, tiles, scalings ------------------------------------------------------------------------
def test_viewpoint_tables_and_fov_per_version(gen):
    az = [30.0, 90.0, 150.0, 210.0, 270.0, 330.0]
    for version, (hi, lo) in {"v1.1": (30.0, -20.0), "v1.2": (20.0, -10.0)}.items():
        g = object.__new__(Zero123PlusGenerator)
        g.version = version
        el, a = g.viewpoints()
        assert el.tolist() == [hi, lo, hi, lo, hi, lo] and a.tolist() == az
    assert ZERO123PLUS_FOV["v1.1"] == pytest.approx(2 * math.degrees(math.atan(16 / 35))) == pytest.approx(49.13, abs=0.01)
    assert ZERO123PLUS_FOV["v1.2"] == 30.0 and gen.fov == 30.0 and gen.version == "v1.2"


def test_split_tiles_is_row_major():
    t = 4
    mosaic = torch.zeros(3, 3 * t, 2 * t)
    for r in range(3):
        for c in range(2):
            mosaic[:, r * t:(r + 1) * t, c * t:(c + 1) * t] = 2 * r + c
    tiles = split_tiles(mosaic)
    assert tiles.shape == (6, 3, t, t)
    for i in range(6):
        assert bool((tiles[i] == i).all())
    with pytest.raises(ValueError, match="mosaic"):
        split_tiles(torch.zeros(3, 12, 12))


def test_latent_scalings_known_values_and_round_trip():
    assert float(scale_latents(torch.tensor(0.0))) == pytest.approx(-0.165)
    assert float(scale_latents(torch.tensor(1 / 0.18215))) == pytest.approx((1 - 0.22) * 0.75)
    assert float(unscale_latents(torch.tensor(0.585))) == pytest.approx(1 / 0.18215)
    z = torch.randn(2, 4, 3, 5)
    assert torch.allclose(unscale_latents(scale_latents(z)), z, atol=1e-5)
    assert torch.allclose(scale_latents(unscale_latents(z)), z, atol=1e-5)
    assert float(unscale_image(torch.tensor(0.625))) == pytest.approx(1.0)
    assert to_unit(torch.tensor([-1.0, 0.0, 1.0, 3.0])).tolist() == [0.0, 0.5, 1.0, 1.0]


def test_fe_vae_normalisation_and_preprocessing(gen):
    assert vae_normalise(torch.tensor([0.0, 0.5, 1.0])).tolist() == pytest.approx([-0.625, 0.0, 0.625])
    grey = np.full((48, 48, 3), GREY, np.uint8)
    v, c = gen.pipeline.preprocess(grey)
    assert v.shape == (1, 3, 64, 64) and c.shape == (1, 3, 32, 32)
    assert torch.allclose(v, torch.full_like(v, (GREY / 255 - 0.5) / 0.8), atol=1e-6)
    mean = torch.tensor([0.48145466, 0.4578275, 0.40821073]).view(1, 3, 1, 1)
    std = torch.tensor([0.26862954, 0.26130258, 0.27577711]).view(1, 3, 1, 1)
    assert torch.allclose(c, (GREY / 255 - mean) / std * torch.ones_like(c), atol=1e-5)


def _reference_preprocess(image8, spec):
    """Reference: CLIPImageProcessor's PIL path written out: resize, centre crop, / 255, (x - mean) / std."""
    from PIL import Image

    pil = Image.fromarray(image8).resize((spec["size"], spec["size"]), Image.Resampling(spec["resample"]))
    a = np.asarray(pil, dtype=np.float32) / np.float32(255.0)
    o = (spec["size"] - spec["crop"]) // 2
    a = a[o:o + spec["crop"], o:o + spec["crop"]]
    a = (a - np.asarray(spec["mean"], dtype=np.float32)) / np.asarray(spec["std"], dtype=np.float32)
    return torch.from_numpy(np.ascontiguousarray(a.transpose(2, 0, 1)))[None]


@pytest.mark.parametrize("side", [48, 64, 100, 333])
def test_preprocessing_is_the_pil_clip_image_processor(gen, side):
    """transformers' PIL CLIPImageProcessor = its path written out (fp32, atol 1e-6), bilinear fe_vae and bicubic fe_clip."""
    import transformers

    p = gen.pipeline
    assert type(p.processors[0]).__name__ in ("CLIPImageProcessorPil", "CLIPImageProcessor")
    if hasattr(transformers, "CLIPImageProcessorPil"):
        assert isinstance(p.processors[0], transformers.CLIPImageProcessorPil)
    image8 = np.random.default_rng(side).integers(0, 256, (side, side, 3), dtype=np.uint8)
    v, c = p.preprocess(image8)
    for got, spec in ((v, p.fe_vae), (c, p.fe_clip)):
        ref = _reference_preprocess(image8, spec)
        assert got.dtype == torch.float32 and got.shape == ref.shape == (1, 3, spec["crop"], spec["crop"])
        assert (got - ref).abs().max().item() <= 1e-6
    spec = {**p.fe_clip, "size": 40, "crop": 32}  # a crop smaller than the resize: the centre crop
    got = clip_image_processor(spec)(images=image8, return_tensors="pt", input_data_format="channels_last").pixel_values
    assert (got - _reference_preprocess(image8, spec)).abs().max().item() <= 1e-6


def test_condition_latent_is_an_unscaled_posterior_sample(gen):
    p = gen.pipeline
    pixels = vae_normalise(torch.rand(1, 3, 64, 64))
    lat = p.encode_condition(pixels, torch.Generator().manual_seed(3))
    post = p.vae.encode(pixels).latent_dist
    noise = torch.randn(post.mean.shape, generator=torch.Generator().manual_seed(3))
    assert lat.shape == (1, 4, 8, 8) and lat.dtype == torch.float32
    assert torch.allclose(lat, post.mean + post.std * noise, atol=1e-5)  # no x 0.18215


def test_pipeline_conditions_on_the_image_and_the_zero_normalised_uncond(gen, view, monkeypatch):
    p = gen.pipeline
    seen = []
    original = p.encode_condition
    monkeypatch.setattr(p, "encode_condition", lambda x, g: seen.append(x.clone()) or original(x, g))
    image8 = gen.input_image(view)
    p(image8, tile_size=32, steps=1, guidance=4.0)
    assert len(seen) == 2
    assert torch.equal(seen[0], p.preprocess(image8)[0]) and bool((seen[1] == 0).all())
    seen.clear()
    p(image8, tile_size=32, steps=1, guidance=1.0)  # unguided: the condition only
    assert len(seen) == 1


def test_ramp_conditioning_shape_values_and_uncond(gen):
    text, emb, ramp = torch.randn(1, 77, 32), torch.randn(1, 32), torch.linspace(0, 1.2, 77)
    out = ramp_conditioning(text, emb, ramp)
    assert out.shape == (1, 77, 32)
    for k in (0, 40, 76):
        assert torch.allclose(out[0, k], text[0, k] + ramp[k] * emb[0])
    with pytest.raises(ValueError, match="ramp"):
        ramp_conditioning(text, emb, ramp[:10])
    p = gen.pipeline
    clip = torch.randn(1, 3, 32, 32)
    uncond, cond = p.prompt_embeds(clip)
    text = p.text_embeds()
    image = p.vision_encoder(pixel_values=clip).image_embeds
    assert uncond.shape == cond.shape == (1, 77, 32)
    assert torch.equal(uncond, text)
    assert torch.allclose(cond, text + p.ramp[None, :, None] * image[:, None, :], atol=1e-6)


# -- reference attention --------------------------------------------------------------------------------
@pytest.fixture()
def unet():
    return random_components()["unet"]


def test_reference_attention_wraps_self_attention_only(unet):
    before = dict(unet.attn_processors)
    state = install_reference_attention(unet)
    after = unet.attn_processors
    assert set(after) == set(before)
    n1 = [k for k in after if k.endswith("attn1.processor")]
    assert len(n1) >= 3 and all(isinstance(after[k], ReferenceAttnProcessor) and after[k].processor is before[k] for k in n1)
    assert all(after[k] is before[k] for k in after if k.endswith("attn2.processor"))  # cross-attention untouched
    assert state.mode is None
    with pytest.raises(ValueError, match="already"):
        install_reference_attention(unet)


def _pipeline_over(unet):
    parts = random_components()
    parts.pop("tile_size")
    parts["unet"] = unet
    return Zero123PlusPipeline(**parts)


def test_reference_tokens_are_appended_to_keys_and_values(unet):
    p = _pipeline_over(unet)
    x, ref = torch.randn(2, 4, 12, 8), torch.randn(2, 4, 8, 8)
    t, emb = torch.tensor(500.0), torch.randn(2, 77, 32)
    block = unet.down_blocks[0].attentions[0].transformer_blocks[0]
    lens = {}
    hooks = [m.register_forward_hook(lambda mod, inp, out, n=n: lens.setdefault(n, []).append(inp[0].shape[1]))
             for n, m in (("q1", block.attn1.to_q), ("k1", block.attn1.to_k), ("v1", block.attn1.to_v), ("k2", block.attn2.to_k))]
    out = p.unet_with_reference(x, t, emb, ref)
    for h in hooks:
        h.remove()
    # the reference pass (64 tokens, plain) then the main pass (96 queries; 96 + 64 keys/values); cross-attention 77
    assert lens["q1"] == [64, 96] and lens["k1"] == [64, 96 + 64] and lens["v1"] == [64, 96 + 64]
    assert lens["k2"] == [77, 77]
    assert out.shape == (2, 4, 12, 8) and out.dtype == torch.float32
    assert p.reference.mode is None and not p.reference.store
    assert torch.equal(out, p.unet_with_reference(x, t, emb, ref))
    assert not torch.allclose(out, p.unet_with_reference(x, t, emb, torch.randn(2, 4, 8, 8)))  # it depends on the reference


def test_a_reference_equal_to_the_target_gives_the_plain_unet(unet):
    """Duplicated keys/values leave every softmax average unchanged: ref == target ⇒ the stock UNet's output."""
    plain_unet = random_components()["unet"]
    p = _pipeline_over(unet)
    x, t, emb = torch.randn(2, 4, 12, 8), torch.tensor(321.0), torch.randn(2, 77, 32)
    with torch.no_grad():
        plain = plain_unet(x, t, encoder_hidden_states=emb).sample
        ours = p.unet_with_reference(x, t, emb, x)
    assert torch.allclose(ours, plain, atol=1e-5)
    assert not torch.allclose(p.unet_with_reference(x, t, emb, x.flip(-1)), plain, atol=1e-3)


# -- input and framing ----------------------------------------------------------------------------------
def test_input_is_composited_on_grey_127(gen, view):
    image8 = gen.input_image(view)
    m = view.mask.numpy()
    assert image8.shape == (view.size, view.size, 3) and image8.dtype == np.uint8
    assert (image8[~m] == GREY).all()
    expected = (view.image.permute(1, 2, 0).numpy() * 255).round().astype(np.uint8)
    assert (image8[m] == expected[m]).all()
    g = composite_on_grey(torch.ones(3, 4, 4), torch.eye(4, dtype=torch.bool))
    assert torch.allclose(g[:, 0, 1], torch.full((3,), GREY / 255)) and bool((g[:, 2, 2] == 1).all())


def test_input_fill_repads_on_grey(view):
    g = object.__new__(Zero123PlusGenerator)
    g.input_fill = 0.75
    image8 = g.input_image(view)
    obj = (image8 != GREY).any(-1)
    ys, xs = np.nonzero(obj)
    assert max(xs.max() - xs.min() + 1, ys.max() - ys.min() + 1) / image8.shape[0] == pytest.approx(0.75, abs=0.02)


def _disc_tile(cx, cy, side=160, r=24.0):
    yy, xx = np.mgrid[:side, :side]
    disc = (xx - cx) ** 2 + (yy - cy) ** 2 <= r * r
    tile = np.full((side, side, 3), GREY, np.uint8)
    tile[disc] = (220, 40, 40)
    return torch.from_numpy(tile).permute(2, 0, 1).float() / 255.0, disc


@pytest.mark.parametrize("where", ["right", "above"])
def test_an_off_centre_disc_on_grey_is_centred_and_its_viewpoint_turned(where):
    cx, cy = (115.0, 79.5) if where == "right" else (79.5, 40.0)
    tile, disc = _disc_tile(cx, cy)
    images, el, az = frame_views(tile[None], [20.0], [30.0], fov=30.0, size=64, background=float(GREY))
    obj = (images[0] < 0.9).any(0).numpy()  # on white after framing
    ys, xs = np.nonzero(obj)
    assert abs(xs.mean() - 31.5) < 1.5 and abs(ys.mean() - 31.5) < 1.5
    ys0, xs0 = np.nonzero(disc)
    rect = geometry.look_at_rotation([xs0.min(), ys0.min(), xs0.max(), ys0.max()], fov_intrinsics(30.0, 160))
    e, a = geometry.rotation_to_viewpoint(rect @ geometry.viewpoint_to_rotation(20.0, 30.0))
    assert float(el[0]) == pytest.approx(float(e), abs=1e-9) and float(az[0]) == pytest.approx(float(a), abs=1e-9)
    # geometry.py: azimuth grows as the camera moves along its own +x (right). Turning the camera right (towards an
    # object right of centre) swings its forward axis to +x, so the viewpoint it looks from, -forward, moves to -x:
    # the azimuth decreases. Turning it up (an object above centre) points it higher: the elevation decreases.
    if where == "right":
        assert float(az[0]) < 30.0 - 1.0 and abs(float(el[0]) - 20.0) < 0.5
    else:
        assert float(el[0]) < 20.0 - 1.0 and abs(float(az[0]) - 30.0) < 0.5


# -- generation -----------------------------------------------------------------------------------------
def test_generate_smoke(gen, backbone, view):
    out = gen.generate(backbone, view, 30.0, progress=True)
    assert len(out) == 6 and out.images.shape == (6, 3, 256, 256) and out.images.dtype == torch.float32
    assert float(out.images.min()) >= 0.0 and float(out.images.max()) <= 1.0 and out.images.device.type == "cpu"
    table_el, table_az = gen.viewpoints()
    assert torch.allclose(out.elevation, table_el, atol=2.0)  # noise is framed as the whole tile: a small turn
    assert torch.allclose(out.azimuth, table_az, atol=2.0)
    assert [m["tile"] for m in out.meta] == list(range(6)) and all(m["declared"] for m in out.meta)
    json.dumps(out.meta)
    assert gen.license == "n/a (random weights)" and "CC-BY-NC-4.0" in LICENSE
    ident = gen.identity()
    assert ident["class"].endswith("Zero123PlusGenerator") and ident["version"] == "v1.2"
    assert (ident["source"], ident["steps"], ident["guidance"], ident["seed"], ident["dtype"]) == ("random:tiny:0", 2, 4.0, 0, "float32")


def test_declared_meta_of_a_posed_reference(gen, backbone, view):
    posed = type(view)(**{**view.__dict__, "meta": {"looked_at_viewpoint": {"elevation": 25.0, "azimuth": 100.0}}})
    out = gen.generate(backbone, posed, 25.0)
    assert [m["looked_at_viewpoint"]["azimuth"] for m in out.meta] == pytest.approx(((out.azimuth + 100.0) % 360).tolist())


def test_generation_is_deterministic_for_a_seed(gen, view):
    a, b = gen.tiles(view), gen.tiles(view)
    assert torch.equal(a, b)
    torch.manual_seed(123)  # the global RNG plays no part
    assert torch.equal(a, gen.tiles(view))
    other = copy.copy(gen)
    other.seed = 1
    assert not torch.equal(a, other.tiles(view))


def test_missing_elevation_is_refused(gen, backbone, view):
    with pytest.raises(ValueError, match="--ref-elevation or use elevation=one2345"):
        gen.generate(backbone, view, None)
    with pytest.raises(ValueError):
        gen.generate(backbone, view, 120.0)


# -- folders and configs --------------------------------------------------------------------------------
def _write_folder(root: Path, seed: int = 0) -> tuple[Path, dict]:
    parts = random_components(seed=seed)
    for name in ("unet", "vae", "text_encoder", "tokenizer", "vision_encoder", "scheduler"):
        parts[name].save_pretrained(root / name)
    for name in ("feature_extractor_vae", "feature_extractor_clip"):
        (root / name).mkdir()
        (root / name / "preprocessor_config.json").write_text(json.dumps({**parts[name], "image_processor_type": "CLIPImageProcessor"}))
    (root / "model_index.json").write_text(json.dumps({
        "_class_name": ["pipeline", "Zero123PlusPipeline"], "ramping_coefficients": parts["ramping_coefficients"],
        "unet": ["diffusers", "UNet2DConditionModel"], "vae": ["diffusers", "AutoencoderKL"]}))
    return root, parts


def test_loader_reads_a_folder_in_the_published_layout(tmp_path, view):
    root, _ = _write_folder(tmp_path / "zp", seed=5)
    loaded = Zero123PlusGenerator.from_pretrained(root, version="v1.2", device="cpu", steps=2, seed=5, tile_size=32)
    built = Zero123PlusGenerator.random(seed=5, steps=2)
    assert loaded.identity()["source"] == str(root) and loaded.license == LICENSE
    assert loaded.pipeline.fe_vae == built.pipeline.fe_vae and torch.equal(loaded.pipeline.ramp, built.pipeline.ramp)
    assert torch.allclose(loaded.tiles(view), built.tiles(view), atol=1e-5)
    bf16 = Zero123PlusGenerator.from_pretrained(root, dtype="bfloat16", device="cpu", tile_size=32)
    p = bf16.pipeline
    assert {p.unet.dtype, p.vae.dtype, p.text_encoder.dtype, p.vision_encoder.dtype} == {torch.bfloat16}


def test_incomplete_or_wrong_folders_are_refused(tmp_path):
    with pytest.raises(ValueError, match="does not exist.*huggingface-cli download sudo-ai/zero123plus-v1.2"):
        Zero123PlusGenerator.from_pretrained(tmp_path / "nothing")
    root = tmp_path / "zp"
    root.mkdir()
    (root / "unet").mkdir()
    (root / "unet" / "config.json").write_text("{}")
    (root / "model_index.json").write_text(json.dumps({"_class_name": "Zero123PlusPipeline"}))
    with pytest.raises(ValueError) as err:
        Zero123PlusGenerator.from_pretrained(root, device="cpu")
    msg = str(err.value)
    for missing in ("unet/ weights", "vae/", "text_encoder/", "tokenizer/", "vision_encoder/", "feature_extractor_clip/",
                    "feature_extractor_vae/", "scheduler/", "ramping_coefficients", "huggingface-cli download"):
        assert missing in msg, missing
    full, _ = _write_folder(tmp_path / "v11")
    index = json.loads((full / "model_index.json").read_text())
    index["ramping_coefficients"] = [0.0, 0.2060] + [0.5] * 75  # how the v1.1 ramp starts
    (full / "model_index.json").write_text(json.dumps(index))
    with pytest.raises(ValueError, match="v1.1 weights.*pass version=v1.1"):
        Zero123PlusGenerator.from_pretrained(full, version="v1.2", device="cpu")


@pytest.mark.parametrize("name,fn", [("zero123plus", Zero123PlusGenerator.from_pretrained),
                                     ("zero123plus_tiny_random", Zero123PlusGenerator.random)])
def test_configs_name_their_loader_and_folder(name, fn):
    # that every other value is a parameter and equals its signature default: tests/core/test_config_defaults.py
    node = OmegaConf.load(CONFIGS / f"{name}.yaml")
    cfg = OmegaConf.to_container(OmegaConf.merge({"seed": 0, "weights_dir": "W", "g": node}), resolve=True)["g"]
    assert cfg.pop("_target_") == f"gen2sm.generators.zero123plus.Zero123PlusGenerator.{fn.__name__}"
    if name == "zero123plus":
        assert cfg.pop("path") == "W/zero123plus-v1.2"
    assert cfg  # the settings themselves


def test_the_tiny_config_instantiates():
    from hydra.utils import instantiate

    from gen2sm.config import compose

    node = compose(None, ["generator=zero123plus_tiny_random", "seed=0"])  # its settings include generator/base/zero123plus.yaml
    g = instantiate(node.generator, steps=1)
    assert isinstance(g, Zero123PlusGenerator) and g.steps == 1 and g.identity()["source"] == "random:tiny:0"
