"""The flow matcher: a known shift and scale, the coverage rule, bad settings; the union and its names;
the essential initializer's default (SIFT + flow) on a held-out render pair."""

import numpy as np
import pytest

from gen2sm.matching import FlowMatcher, SIFTMatcher, UnionMatcher, build_matcher


def _smooth_texture(h=160, w=160, seed=0):
    """A smoothly textured object (a disc of smooth colour noise) on white, as (H, W, 3) uint8: few keypoints, good flow."""
    import cv2

    rng = np.random.default_rng(seed)
    tex = cv2.resize(rng.random((h // 8, w // 8, 3)), (w, h), interpolation=cv2.INTER_CUBIC)
    img = (np.clip(tex, 0, 1) * 200).astype(np.uint8)
    yy, xx = np.mgrid[:h, :w]
    img[(yy - h / 2) ** 2 + (xx - w / 2) ** 2 > (0.4 * min(h, w)) ** 2] = 255
    return img


def test_flow_recovers_a_known_shift_everywhere_on_the_object():
    img = _smooth_texture()
    shifted = np.full_like(img, 255)
    shifted[3:, 6:] = img[:-3, :-6]  # content moves by (+6, +3) pixels
    coverage, m = FlowMatcher().coverage_and_matches(img, shifted)
    assert coverage > 0.8 and len(m) > 500  # a dense field, where SIFT finds far fewer
    assert len(SIFTMatcher().match(img, shifted)) < len(m)
    np.testing.assert_allclose(np.median(m.points1 - m.points0, axis=0), [6.0, 3.0], atol=0.2)
    assert ((m.confidence > 0) & (m.confidence <= 1)).all()
    on = img[np.rint(m.points0[:, 1]).astype(int), np.rint(m.points0[:, 0]).astype(int)]
    assert (on <= 245).any(axis=-1).all()  # samples only on the object


def test_flow_ends_are_in_the_second_images_pixels_when_sizes_differ():
    import cv2

    img = _smooth_texture(seed=1)
    big = cv2.resize(img, (320, 320), interpolation=cv2.INTER_LINEAR)
    m = FlowMatcher().match(img, big)
    assert len(m) > 500
    np.testing.assert_allclose(np.median(m.points1 - (2 * (m.points0 + 0.5) - 0.5), axis=0), [0.0, 0.0], atol=0.3)


def test_flow_between_unrelated_images_has_low_coverage_and_returns_nothing():
    a, b = _smooth_texture(seed=2), np.ascontiguousarray(np.rot90(_smooth_texture(seed=3)))
    matcher = FlowMatcher()
    coverage, raw = matcher.coverage_and_matches(a, b)
    none = matcher.match(a, b)
    assert coverage < matcher.min_coverage and len(none) == 0 and none.info == {"flow_coverage": coverage} == raw.info
    assert len(FlowMatcher(min_coverage=0.0).match(a, b)) == len(raw)
    blank = np.full((64, 64, 3), 255, np.uint8)
    assert len(FlowMatcher().match(blank, blank)) == 0  # no object: no samples, no error


def test_flow_and_union_settings_are_checked():
    for bad in ({"stride": 0}, {"max_fb_error": 0.0}, {"min_coverage": 1.5}, {"preset": "slow"}):
        with pytest.raises(ValueError):
            FlowMatcher(**bad)
    with pytest.raises(ValueError, match="two or more"):
        UnionMatcher([SIFTMatcher()])
    with pytest.raises(ValueError, match="one mapping per part"):
        build_matcher("sift+flow", ratio=0.8)
    with pytest.raises(ValueError, match="unknown matcher 'orb'"):
        build_matcher("sift+orb")


def test_union_concatenates_its_parts_in_order():
    img = _smooth_texture(seed=4)
    shifted = np.full_like(img, 255)
    shifted[2:, 4:] = img[:-2, :-4]
    union = build_matcher("sift+flow", flow={"stride": 8})
    assert isinstance(union, UnionMatcher) and union.name == "sift+flow" and union.matchers[1].stride == 8
    s, f, u = SIFTMatcher().match(img, shifted), FlowMatcher(stride=8).match(img, shifted), union.match(img, shifted)
    assert len(u) == len(s) + len(f)
    np.testing.assert_array_equal(u.points0, np.concatenate([s.points0, f.points0]))
    assert union.identity()["matchers"][1]["stride"] == 8
    # the parts' info merged, with the count each part gave; a selection and the swap keep it
    assert u.info == {"flow_coverage": f.info["flow_coverage"], "matches_by_part": {"sift": len(s), "flow": len(f)}}
    assert u.select(np.zeros(len(u), bool)).info == u.info == u.swapped().info and u.info["flow_coverage"] > 0.5


def test_essential_refusal_says_how_much_flow_kept():
    from gen2sm.images import load_view
    from gen2sm.initializers import EssentialInitializer, InitializerRefused

    a, b = _smooth_texture(seed=2), np.ascontiguousarray(np.rot90(_smooth_texture(seed=3)))
    init = EssentialInitializer(matcher="flow")
    with pytest.raises(InitializerRefused, match=r"fewer than 12: the geometry is not determined \(flow kept \d+% of the object's samples"):
        init.relative_rotation(load_view(a, name="a"), load_view(b, name="b"))
    from gen2sm.matching import Matches

    empty = Matches.empty({"x": 1})
    assert len(empty) == 0 and empty.points0.shape == (0, 2) and empty.info == {"x": 1} and Matches.empty().info == {}


def test_essential_default_matches_with_sift_and_flow_and_recovers_a_small_change():
    """Known answer on a held-out textured render pair 15 degrees apart (the true masks)."""
    pytest.importorskip("pyrender")
    import torch

    from gen2sm import geometry
    from gen2sm.data.pairs import SyntheticPair
    from gen2sm.data.synthetic import Renderer, load_mesh
    from gen2sm.eval.baseline import InitializerEstimator
    from gen2sm.images import load_view
    from gen2sm.initializers import EssentialInitializer

    ini = EssentialInitializer()
    assert ini.matcher.name == "sift+flow" and "no weights" in ini.license
    pair = SyntheticPair("procedural:905000", (30.0, 40.0, 1.8), (38.0, 52.0, 1.8))
    with Renderer(load_mesh(pair.object), size=256) as renderer:
        views = []
        for vp in (pair.reference, pair.query):
            r = renderer.render(*vp)
            v = load_view(r, mask=r.mask)
            views.append(v.with_elevation(v.meta["looked_at_viewpoint"]["elevation"]))
    change = float(geometry.rotation_error(pair.gt_rotation(), torch.eye(3, dtype=torch.float64)))
    est = InitializerEstimator(ini)
    pose = est.estimate(est.prepare_reference(views[0]), views[1])
    assert pose.refused is None
    assert float(geometry.rotation_error(pose.rotation, pair.gt_rotation())) < min(5.0, change / 2)
