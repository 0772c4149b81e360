"""Matchers: SIFT recovers a known shift; the foreground filter; LoFTR from a local file; bad input."""

import numpy as np
import pytest
import torch

from gen2sm.matching import LoFTRMatcher, Matches, SIFTMatcher, build_matcher
from gen2sm.matching.base import foreground, to_uint8


def _texture(h=160, w=160, seed=0):
    """A textured object (random blobs) on a white background, as (H, W, 3) uint8."""
    import cv2

    rng = np.random.default_rng(seed)
    img = np.full((h, w, 3), 255, np.uint8)
    for _ in range(60):
        c = tuple(int(v) for v in rng.integers(0, 200, 3))
        cv2.circle(img, (int(rng.integers(30, w - 30)), int(rng.integers(30, h - 30))), int(rng.integers(2, 9)), c, -1)
    return img


def test_sift_recovers_a_known_shift():
    img = _texture()
    shifted = np.full_like(img, 255)
    shifted[5:, 9:] = img[:-5, :-9]  # content moves by (+9, +5) pixels
    m = SIFTMatcher().match(img, shifted)
    assert len(m) >= 20
    d = np.median(m.points1 - m.points0, axis=0)
    np.testing.assert_allclose(d, [9.0, 5.0], atol=0.3)
    assert ((m.confidence >= 0) & (m.confidence <= 1)).all()


def test_sift_upscaled_keypoints_are_in_input_pixels():
    img = _texture(seed=1)
    for up in (1.0, 2.0):
        m = SIFTMatcher(upscale=up).match(img, img)
        assert len(m) > 10
        np.testing.assert_allclose(m.points0, m.points1, atol=1e-6)  # an image matched with itself
        assert m.points0.max() < 160 and m.points0.min() >= 0


def test_foreground_filter_drops_matches_on_white():
    img = _texture(seed=2)
    m = SIFTMatcher().match_foreground(img, img)
    fg = foreground(img)
    xi, yi = np.rint(m.points0).astype(int).T
    assert len(m) > 0 and fg[yi, xi].all()
    blank = np.full((64, 64, 3), 255, np.uint8)
    assert len(SIFTMatcher().match(blank, blank)) == 0  # nothing to match: empty, no error


def test_tensor_and_array_inputs_agree():
    img = _texture(seed=3)
    t = torch.from_numpy(img).permute(2, 0, 1).float() / 255.0
    a, b = SIFTMatcher().match(img, img), SIFTMatcher().match(t, t)
    np.testing.assert_allclose(a.points0, b.points0)


def test_bad_input_and_unknown_matcher():
    with pytest.raises(ValueError, match="unknown matcher 'orb'"):
        build_matcher("orb")
    with pytest.raises(ValueError, match="ratio"):
        SIFTMatcher(ratio=1.5)
    with pytest.raises(ValueError, match=r"\(3, H, W\)"):
        to_uint8(torch.zeros(1, 8, 8))
    with pytest.raises(ValueError, match="uint8"):
        to_uint8(np.zeros((8, 8, 3), np.float32))
    with pytest.raises(ValueError, match="disagree"):
        Matches(np.zeros((2, 2)), np.zeros((3, 2)), np.zeros(2))


def test_loftr_needs_a_local_weights_file(tmp_path):
    with pytest.raises(ValueError, match="needs a weights file"):
        LoFTRMatcher()
    with pytest.raises(ValueError, match="does not exist"):
        LoFTRMatcher(tmp_path / "missing.ckpt")
    bad = tmp_path / "bad.ckpt"
    torch.save({"state_dict": {"x": torch.zeros(1)}}, bad)
    with pytest.raises(ValueError, match="does not hold LoFTR weights"):
        LoFTRMatcher(bad, variant="outdoor")


@pytest.mark.slow
def test_loftr_runs_on_random_weights_saved_to_a_file(tmp_path):
    from kornia.feature import LoFTR
    from safetensors.torch import save_file

    torch.manual_seed(0)
    state = LoFTR(pretrained=None).state_dict()
    path = tmp_path / "loftr_random.ckpt"
    torch.save({"state_dict": state}, path)  # the published checkpoints' layout
    m = LoFTRMatcher(path, variant="outdoor", size=128).match(_texture(), _texture())
    assert m.points0.shape[1] == 2 and len(m.points0) == len(m.confidence)
    assert len(m) == 0 or (m.points0.min() >= -1 and m.points0.max() <= 161)
    st = tmp_path / "loftr.safetensors"
    save_file({k: v.contiguous() for k, v in state.items()}, str(st))
    assert isinstance(build_matcher("loftr", weights=st, variant="outdoor", size=64).match(_texture(), _texture()), Matches)


def test_one_registry_the_matcher_config_group(tmp_path):
    """The matchers are the options of the ``matcher`` config group, built with their settings there; the
    elevation estimator's and the initializer's ``matcher`` settings (a name, or names joined by ``+``) go
    through it."""
    from gen2sm.config import available, compose, instantiate_node
    from gen2sm.elevation import ElevationEstimator
    from gen2sm.initializers import Initializer
    from gen2sm.matching import MATCHERS, FlowMatcher, Matcher, UnionMatcher
    from gen2sm.registry import build, option_settings

    assert MATCHERS == tuple(available("matcher")) == ("flow", "loftr", "sift")
    for name, cls in (("sift", SIFTMatcher), ("flow", FlowMatcher)):
        built = build_matcher(name)
        assert type(built) is cls and built.name == name and built.identity() == cls().identity()
        assert option_settings("matcher", name)["_target_"] == f"gen2sm.matching.{cls.__name__}"
    assert build_matcher("sift", ratio=0.8).ratio == 0.8 and build("matcher", "sift", Matcher).ratio == 0.75
    with pytest.raises(ValueError, match="needs a weights file"):  # loftr=: its settings need the file
        build_matcher("loftr")
    # initializer.matcher=sift+flow (the default) and =sift, elevation.matcher=sift and =loftr, through the registry
    union = instantiate_node(compose(None, ["initializer=essential", "initializer.matcher=sift+flow"]), "initializer", Initializer).matcher
    assert isinstance(union, UnionMatcher) and [type(m) for m in union.matchers] == [SIFTMatcher, FlowMatcher]
    assert union.identity() == {"name": "sift+flow", "matchers": [SIFTMatcher().identity(), FlowMatcher().identity()]}
    sift = instantiate_node(compose(None, ["initializer=essential", "initializer.matcher=sift"]), "initializer", Initializer).matcher
    assert type(sift) is SIFTMatcher and sift.identity() == SIFTMatcher().identity()
    elevation = instantiate_node(compose(None, ["elevation=one2345", "elevation.matcher=sift"]), "elevation", ElevationEstimator)
    assert type(elevation.matcher) is SIFTMatcher and elevation.identity()["matcher"] == SIFTMatcher().identity()
    with pytest.raises(ValueError, match="unknown matcher 'orb'"):
        instantiate_node(compose(None, ["elevation=one2345", "elevation.matcher=orb"]), "elevation", ElevationEstimator)
