"""Tests of gen2sm.images: load_view, View, look_at_warp, score_image, generation_thumbnail, read_image.

All inputs are small synthetic numpy pictures (a coloured rectangle or disc on white); expected
values are derived from the official Gen2SM code's preparation rules (look-at rotation, warp, the
two framings) and computed independently here.
"""

from __future__ import annotations

import json
import math
import re
import types

import cv2
import numpy as np
import pytest
import torch
from PIL import Image
from PIL.PngImagePlugin import PngInfo

from gen2sm import geometry, images
from gen2sm.images import META_KEY, View, generation_thumbnail, load_view, look_at_warp, read_image, score_image

RED = (200, 30, 30)
BLUE = (30, 30, 200)
H, W = 64, 80  # small test picture: 80 wide, 64 high


def picture(h=H, w=W, box=(30, 22, 50, 42), colour=RED, bg=255) -> np.ndarray:
    """White (or ``bg``) picture with a filled rectangle ``box = (x1, y1, x2, y2)``, max inclusive."""
    a = np.full((h, w, 3), bg, np.uint8)
    x1, y1, x2, y2 = box
    a[y1 : y2 + 1, x1 : x2 + 1] = colour
    return a


def disc(h=H, w=W, centre=(40.0, 32.0), radius=12.0, colour=BLUE) -> tuple[np.ndarray, np.ndarray]:
    yy, xx = np.mgrid[0:h, 0:w]
    m = (xx - centre[0]) ** 2 + (yy - centre[1]) ** 2 <= radius**2
    a = np.full((h, w, 3), 255, np.uint8)
    a[m] = colour
    return a, m


def default_K(w, h) -> np.ndarray:
    f = math.sqrt(w * w + h * h)
    return np.array([[f, 0.0, w / 2.0], [0.0, f, h / 2.0], [0.0, 0.0, 1.0]])


def own_bbox(mask: np.ndarray) -> tuple[int, int, int, int]:
    cols = np.where(mask.any(axis=0))[0]
    rows = np.where(mask.any(axis=1))[0]
    return int(cols[0]), int(rows[0]), int(cols[-1]), int(rows[-1])


def np_official_look_at(bbox, K) -> np.ndarray:
    """R = Rx(atan v) Ry(-atan u), (u, v) = (bbox centre - principal point) / mean focal (§4)."""
    f = 0.5 * (K[0, 0] + K[1, 1])
    u = (0.5 * (bbox[0] + bbox[2]) - K[0, 2]) / f
    v = (0.5 * (bbox[1] + bbox[3]) - K[1, 2]) / f
    a, b = math.atan(v), -math.atan(u)
    rx = np.array([[1, 0, 0], [0, math.cos(a), -math.sin(a)], [0, math.sin(a), math.cos(a)]])
    ry = np.array([[math.cos(b), 0, math.sin(b)], [0, 1, 0], [-math.sin(b), 0, math.cos(b)]])
    return rx @ ry


def object_extent(img: torch.Tensor, channel: int = 1, thr: float = 0.5):
    """(x1, y1, x2, y2) of the pixels whose ``channel`` is below ``thr`` (the dark channel of the object)."""
    m = (img[channel] < thr).numpy()
    return own_bbox(m)


def dilate(mask: np.ndarray, k: int) -> np.ndarray:
    return cv2.dilate(mask.astype(np.uint8), np.ones((2 * k + 1, 2 * k + 1), np.uint8)).astype(bool)


# --------------------------------------------------------------------------------------------
# load_view: basic structure
# --------------------------------------------------------------------------------------------


class TestLoadViewStructure:
    def test_fields_shapes_dtypes(self):
        v = load_view(picture())
        assert isinstance(v, View)
        assert v.image.shape == (3, 256, 256) and v.image.dtype == torch.float32
        assert v.generation_image.shape == (3, 256, 256) and v.generation_image.dtype == torch.float32
        assert v.mask.shape == (256, 256) and v.mask.dtype == torch.bool
        assert v.K.shape == (3, 3) and v.K.dtype == torch.float64
        assert v.rect.shape == (3, 3) and v.rect.dtype == torch.float64
        assert float(v.image.min()) >= 0.0 and float(v.image.max()) <= 1.0
        assert float(v.generation_image.min()) >= 0.0 and float(v.generation_image.max()) <= 1.0
        assert v.size == 256
        assert v.elevation is None
        assert isinstance(v.bbox, tuple) and len(v.bbox) == 4 and all(isinstance(b, int) for b in v.bbox)

    def test_rect_orthonormal(self):
        v = load_view(picture(box=(2, 3, 20, 15)))
        R = v.rect.numpy()
        np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)
        assert np.linalg.det(R) == pytest.approx(1.0, abs=1e-12)

    @pytest.mark.parametrize("box", [(30, 22, 50, 42), (0, 0, 9, 4), (61, 40, 79, 63), (10, 5, 10, 5)])
    def test_bbox_inclusive_max(self, box):
        a = picture(box=box)
        v = load_view(a, min_object_size=1)  # (10, 5, 10, 5) is one pixel: only the bbox convention is tested here
        assert v.bbox == box
        assert v.bbox == own_bbox((a <= 250).any(axis=-1))

    def test_bbox_of_disc(self):
        a, m = disc(centre=(33.0, 29.0), radius=9.5)
        assert load_view(a).bbox == own_bbox(m)

    def test_default_K(self):
        v = load_view(picture())
        np.testing.assert_allclose(v.K.numpy(), default_K(W, H), rtol=0, atol=1e-12)
        assert float(v.K[0, 0]) == pytest.approx(math.hypot(80, 64))
        assert (float(v.K[0, 2]), float(v.K[1, 2])) == (40.0, 32.0)

    @pytest.mark.parametrize("kind", ["numpy", "list", "tensor"])
    def test_explicit_K_kept(self, kind):
        K = np.array([[150.0, 0.0, 41.0], [0.0, 160.0, 30.5], [0.0, 0.0, 1.0]])
        arg = {"numpy": K, "list": K.tolist(), "tensor": torch.from_numpy(K).float()}[kind]
        v = load_view(picture(), K=arg)
        np.testing.assert_allclose(v.K.numpy(), K, rtol=1e-6)
        assert v.K.dtype == torch.float64
        np.testing.assert_allclose(v.rect.numpy(), np_official_look_at(v.bbox, K), atol=1e-6)

    def test_elevation_and_name(self):
        v = load_view(picture(), elevation=30, name="mug")
        assert v.elevation == 30.0 and isinstance(v.elevation, float)
        assert v.name == "mug"
        assert load_view(picture(), elevation=90).elevation == 90.0
        assert load_view(picture(), elevation=-90).elevation == -90.0

    def test_size_argument(self):
        v = load_view(picture(h=260, w=300, box=(40, 20, 260, 240)), size=128)
        assert v.image.shape == (3, 128, 128) and v.generation_image.shape == (3, 128, 128)
        assert v.mask.shape == (128, 128) and v.size == 128
        # generation: warp shrunk to round(220/256 * 128) = 110 px; object = 221 / 242 of it
        x1, _, x2, _ = object_extent(v.generation_image)
        assert abs((x2 - x1 + 1) - 110 * 221 / 242) <= 2

    def test_mask_matches_object_in_image(self):
        v = load_view(picture(h=200, w=240, box=(60, 50, 180, 150)))
        obj = (v.image[1] < 0.5).numpy()
        m = v.mask.numpy()
        iou = (obj & m).sum() / (obj | m).sum()
        assert iou > 0.95


# --------------------------------------------------------------------------------------------
# load_view: background, masks, alpha
# --------------------------------------------------------------------------------------------


class TestLoadViewBackground:
    def test_white_background_exact_far_from_object(self):
        # non-white background everywhere, object given by the mask: outside it must become exactly white
        rng = np.random.default_rng(0)
        a = rng.integers(0, 200, size=(260, 300, 3), dtype=np.uint8)
        m = np.zeros((260, 300), bool)
        m[20:241, 40:261] = True
        a[m] = RED
        v = load_view(a, mask=m)
        far = ~dilate(v.mask.numpy(), 5)
        assert far.sum() > 1000
        assert (v.image[:, torch.from_numpy(far)] == 1.0).all()
        # generation image: everything outside the pasted (object + margin) square is exactly white
        gfar = ~dilate((v.generation_image[1] < 0.99).numpy(), 3)
        assert gfar.sum() > 10000
        assert (v.generation_image[:, torch.from_numpy(gfar)] == 1.0).all()

    def test_pixels_outside_given_mask_painted_white(self):
        a = picture(box=(10, 10, 30, 30), colour=RED)
        a[40:60, 50:75] = BLUE
        m = np.zeros((H, W), bool)
        m[10:31, 10:31] = True
        v = load_view(a, mask=m)
        assert v.bbox == (10, 10, 30, 30)
        # no blue pixel survives anywhere (blue channel high while red low)
        img = v.image.numpy()
        assert not ((img[2] > 0.6) & (img[0] < 0.4)).any()
        gen = v.generation_image.numpy()
        assert not ((gen[2] > 0.6) & (gen[0] < 0.4)).any()

    def test_mask_overrides_white_detection(self):
        a = picture(box=(10, 10, 30, 30))
        a[40:60, 50:75] = BLUE
        assert load_view(a).bbox == (10, 10, 74, 59)  # white detection sees both
        m = np.zeros((H, W), bool)
        m[40:60, 50:75] = True
        assert load_view(a, mask=m).bbox == (50, 40, 74, 59)

    def test_white_threshold(self):
        a = np.full((H, W, 3), 255, np.uint8)
        a[5:10, 5:10] = 251  # above the default threshold 250: background
        a[30:40, 40:50] = (250, 255, 255)  # one channel <= 250: object
        assert load_view(a).bbox == (40, 30, 49, 39)
        assert load_view(a, white_threshold=251).bbox == (5, 5, 49, 39)

    def test_rgba_alpha_is_mask(self):
        rng = np.random.default_rng(1)
        rgba = np.zeros((H, W, 4), np.uint8)
        rgba[..., :3] = rng.integers(0, 200, size=(H, W, 3))  # nothing white at all
        rgba[20:40, 30:45, 3] = 255
        rgba[50, 70, 3] = 125  # not > 125: background
        rgba[10, 12, 3] = 126  # > 125: object
        v = load_view(rgba)
        assert v.bbox == (12, 10, 44, 39)
        rgba[10, 12, 3] = 0
        assert load_view(rgba).bbox == (30, 20, 44, 39)

    def test_rgba_outside_alpha_painted_white(self):
        # object of 241 px: warp side int(240 * 1.1) = 264 >= 256, so LANCZOS only shrinks and its
        # ringing stays within ~3 output px of the object (upscaling would spread it 3 source px)
        rgba = np.zeros((300, 340, 4), np.uint8)
        rgba[..., :3] = BLUE
        rgba[30:271, 50:291, :3] = RED
        rgba[30:271, 50:291, 3] = 255
        v = load_view(rgba)
        assert v.bbox == (50, 30, 290, 270)
        img = v.image.numpy()
        assert not ((img[2] > 0.6) & (img[0] < 0.4)).any()
        far = ~dilate(v.mask.numpy(), 5)
        assert (v.image[:, torch.from_numpy(far)] == 1.0).all()

    def test_explicit_mask_overrides_alpha(self):
        rgba = np.zeros((H, W, 4), np.uint8)
        rgba[..., :3] = 100
        rgba[20:40, 30:45, 3] = 255
        m = np.zeros((H, W), bool)
        m[5:10, 5:12] = True
        assert load_view(rgba, mask=m).bbox == (5, 5, 11, 9)

    @pytest.mark.parametrize("kind", ["bool", "uint8", "float", "tensor", "pil", "rgb"])
    def test_mask_formats(self, kind):
        a = picture(box=(10, 10, 30, 30))
        m = np.zeros((H, W), bool)
        m[12:20, 14:25] = True
        arg = {
            "bool": m,
            "uint8": m.astype(np.uint8) * 255,
            "float": m.astype(np.float32),
            "tensor": torch.from_numpy(m),
            "pil": Image.fromarray(m.astype(np.uint8) * 255),
            "rgb": np.repeat(m[..., None].astype(np.uint8) * 255, 3, axis=-1),
        }[kind]
        assert load_view(a, mask=arg).bbox == (14, 12, 24, 19)

    def test_uint8_mask_threshold_125(self):
        a = picture(box=(10, 10, 30, 30))
        m = np.zeros((H, W), np.uint8)
        m[12:20, 14:25] = 126
        m[40:50, 50:60] = 125  # not > 125
        assert load_view(a, mask=m).bbox == (14, 12, 24, 19)

    def test_float_mask_threshold_half(self):
        a = picture(box=(10, 10, 30, 30))
        m = np.zeros((H, W), np.float64)
        m[12:20, 14:25] = 0.51
        m[40:50, 50:60] = 0.5
        assert load_view(a, mask=m).bbox == (14, 12, 24, 19)


# --------------------------------------------------------------------------------------------
# load_view: scale and centring of the two model-size images
# --------------------------------------------------------------------------------------------


def expected_score_side(bw: int) -> float:
    """Object side in View.image: (bw + 1) px of footprint, scaled by 256 / (bw * 1.1) (warp side / s_obj)."""
    return (bw + 1) * 256.0 / (bw * 1.1)


class TestLoadViewScale:
    def test_large_object_fills_1_over_1p1_and_centred(self):
        a = picture(h=260, w=300, box=(40, 20, 260, 240))  # 221 x 221 px, centred at (150, 130)
        v = load_view(a)
        np.testing.assert_allclose(v.rect.numpy(), np.eye(3), atol=1e-9)
        x1, y1, x2, y2 = object_extent(v.image)
        side = x2 - x1 + 1
        assert abs(side - 256 / 1.1) <= 3
        assert abs(side - expected_score_side(220)) <= 1.5
        assert abs((y2 - y1 + 1) - side) <= 1
        assert abs(0.5 * (x1 + x2) - 127.5) <= 2 and abs(0.5 * (y1 + y2) - 127.5) <= 2

    def test_large_object_generation_shrunk_to_220(self):
        a = picture(h=260, w=300, box=(40, 20, 260, 240))
        S = int(220 * 1.1)
        assert S > 220
        v = load_view(a)
        x1, y1, x2, y2 = object_extent(v.generation_image)
        # the S-px warp is thumbnailed to 220 px; the object is 221 / S of it
        assert abs((x2 - x1 + 1) - 220 * 221 / S) <= 1.5
        assert abs((y2 - y1 + 1) - 220 * 221 / S) <= 1.5
        assert abs(0.5 * (x1 + x2) - 127.5) <= 2 and abs(0.5 * (y1 + y2) - 127.5) <= 2
        # the object in the generation image is smaller than in the score image: about 220/256 of it
        sx1, _, sx2, _ = object_extent(v.image)
        assert (x2 - x1 + 1) / (sx2 - sx1 + 1) == pytest.approx(220 / 256, abs=0.02)

    def test_small_object_not_enlarged_in_generation_image(self):
        a = picture(box=(30, 22, 50, 42))  # 21 x 21 px at the image centre (40, 32)
        S = int(20 * 1.1)
        assert S < 220
        v = load_view(a)
        x1, y1, x2, y2 = object_extent(v.generation_image)
        # pasted as is: the object keeps its 21 px (S/S_obj ~ 1), centred on the canvas
        assert abs((x2 - x1 + 1) - 21) <= 1
        assert abs((y2 - y1 + 1) - 21) <= 1
        assert abs(0.5 * (x1 + x2) - 127.5) <= 2 and abs(0.5 * (y1 + y2) - 127.5) <= 2
        # the generation canvas outside the pasted S x S warp is pure white
        lo = (256 - S) // 2
        outside = torch.ones(256, 256, dtype=torch.bool)
        outside[lo : lo + S, lo : lo + S] = False
        assert (v.generation_image[:, outside] == 1.0).all()

    def test_small_object_score_image_upscaled(self):
        v = load_view(picture(box=(30, 22, 50, 42)))
        x1, y1, x2, y2 = object_extent(v.image)
        # enlarged to fill ~1/1.1 of the frame (plus one source-pixel footprint of 256/22 ~ 12 px)
        assert abs((x2 - x1 + 1) - expected_score_side(20)) <= 3
        assert (x2 - x1 + 1) > 256 / 1.1 - 3
        # centred up to the official half-warp-pixel offset (K_new principal point = S/2): 128/S ~ 6 px
        assert abs(0.5 * (x1 + x2) - 127.5) <= 8 and abs(0.5 * (y1 + y2) - 127.5) <= 8

    def test_non_square_object_longest_side(self):
        a = picture(h=200, w=240, box=(20, 70, 220, 130))  # 201 x 61, centred at (120, 100)
        v = load_view(a)
        x1, y1, x2, y2 = object_extent(v.image)
        assert abs((x2 - x1 + 1) - expected_score_side(200)) <= 2
        assert abs((y2 - y1 + 1) - 61 * 256 / (200 * 1.1)) <= 2
        assert abs(0.5 * (y1 + y2) - 127.5) <= 2

    def test_off_centre_object_is_centred_by_look_at(self):
        a = picture(h=200, w=240, box=(150, 20, 209, 69))  # top right
        v = load_view(a)
        x1, y1, x2, y2 = object_extent(v.image)
        assert abs(0.5 * (x1 + x2) - 127.5) <= 7 and abs(0.5 * (y1 + y2) - 127.5) <= 7
        assert (x2 - x1 + 1) > 200  # still fills most of the frame


# --------------------------------------------------------------------------------------------
# load_view: look-at rotation
# --------------------------------------------------------------------------------------------


class TestLoadViewRect:
    def test_centred_object_identity(self):
        v = load_view(picture(box=(30, 22, 50, 42)))  # centre (40, 32) = (w/2, h/2)
        np.testing.assert_allclose(v.rect.numpy(), np.eye(3), atol=1e-9)

    def test_centred_disc_identity(self):
        a, _ = disc(centre=(40.0, 32.0), radius=10.0)
        np.testing.assert_allclose(load_view(a).rect.numpy(), np.eye(3), atol=1e-9)

    @pytest.mark.parametrize("box", [(55, 5, 74, 19), (0, 40, 12, 63), (60, 50, 79, 63)])
    def test_off_centre_rect_is_look_at_rotation(self, box):
        v = load_view(picture(box=box))
        K = default_K(W, H)
        np.testing.assert_allclose(v.rect.numpy(), geometry.look_at_rotation(v.bbox, K).numpy(), atol=1e-12)
        np.testing.assert_allclose(v.rect.numpy(), np_official_look_at(box, K), atol=1e-12)
        assert np.abs(v.rect.numpy() - np.eye(3)).max() > 0.05

    def test_exact_look_at_option(self):
        box = (55, 5, 74, 19)
        v = load_view(picture(box=box), exact_look_at=True)
        np.testing.assert_allclose(
            v.rect.numpy(), geometry.look_at_rotation(box, default_K(W, H), exact=True).numpy(), atol=1e-12
        )
        assert np.abs(v.rect.numpy() - np_official_look_at(box, default_K(W, H))).max() > 1e-5

    def test_rect_uses_given_K(self):
        K = np.array([[120.0, 0.0, 60.0], [0.0, 120.0, 10.0], [0.0, 0.0, 1.0]])
        v = load_view(picture(box=(30, 22, 50, 42)), K=K)
        np.testing.assert_allclose(v.rect.numpy(), np_official_look_at((30, 22, 50, 42), K), atol=1e-12)


# --------------------------------------------------------------------------------------------
# load_view: input types, files and metadata
# --------------------------------------------------------------------------------------------


def _png_bytes_with_meta(a: np.ndarray, meta: dict | str) -> PngInfo:
    info = PngInfo()
    info.add_text(META_KEY, meta if isinstance(meta, str) else json.dumps(meta))
    return info


class TestLoadViewInputs:
    def test_uint8_vs_float_identical(self):
        a = picture(box=(12, 9, 60, 50))
        a[20:30, 20:30] = (17, 140, 251)
        ref = load_view(a)
        for f in (a.astype(np.float64) / 255.0, a.astype(np.float32) / np.float32(255.0)):
            v = load_view(f)
            assert torch.equal(v.image, ref.image)
            assert torch.equal(v.generation_image, ref.generation_image)
            assert v.bbox == ref.bbox

    def test_tensor_and_pil_identical(self):
        a = picture(box=(12, 9, 60, 50))
        ref = load_view(a)
        t = torch.from_numpy(a).permute(2, 0, 1).float() / 255.0
        assert torch.equal(load_view(t).image, ref.image)
        assert torch.equal(load_view(Image.fromarray(a)).image, ref.image)

    def test_grayscale_array(self):
        g = np.full((H, W), 255, np.uint8)
        g[10:20, 30:50] = 40
        v = load_view(g)
        assert v.bbox == (30, 10, 49, 19)
        assert torch.equal(v.image[0], v.image[1]) and torch.equal(v.image[1], v.image[2])

    def test_png_path(self, tmp_path):
        a = picture(box=(12, 9, 60, 50))
        p = tmp_path / "object.png"
        Image.fromarray(a).save(p)
        for src in (p, str(p)):
            v = load_view(src)
            assert v.name == "object.png"
            assert v.bbox == (12, 9, 60, 50)
            assert torch.equal(v.image, load_view(a).image)
        assert load_view(p, name="other").name == "other"

    def test_rgba_png_path(self, tmp_path):
        rgba = np.zeros((H, W, 4), np.uint8)
        rgba[..., :3] = 90
        rgba[20:40, 30:45, 3] = 255
        p = tmp_path / "cut.png"
        Image.fromarray(rgba, "RGBA").save(p)
        assert load_view(p).bbox == (30, 20, 44, 39)

    def test_mask_path(self, tmp_path):
        a = picture(box=(10, 10, 30, 30))
        m = np.zeros((H, W), np.uint8)
        m[12:20, 14:25] = 255
        p = tmp_path / "mask.png"
        Image.fromarray(m).save(p)
        assert load_view(a, mask=p).bbox == (14, 12, 24, 19)
        with pytest.raises(ValueError, match="mask"):
            load_view(a, mask=tmp_path / "missing_mask.png")

    def test_text_file_is_rejected_naming_path(self, tmp_path):
        p = tmp_path / "notes.png"
        p.write_text("this is not an image\n")
        with pytest.raises(ValueError, match=re.escape(str(p))):
            load_view(p)
        q = tmp_path / "notes.txt"
        q.write_text("hello")
        with pytest.raises(ValueError, match=re.escape(str(q))):
            load_view(str(q))

    def test_missing_file(self, tmp_path):
        p = tmp_path / "nope.png"
        with pytest.raises(ValueError, match="does not exist"):
            load_view(p)
        with pytest.raises(ValueError, match=re.escape(str(p))):
            load_view(str(p))

    def test_directory_is_not_a_file(self, tmp_path):
        with pytest.raises(ValueError, match="not a file"):
            load_view(tmp_path)

    def test_png_meta_chunk(self, tmp_path):
        a = picture(box=(30, 22, 50, 42))
        p = tmp_path / "render.png"
        Image.fromarray(a).save(p, pnginfo=_png_bytes_with_meta(a, {"object": "cube", "elevation": 20.0}))
        v = load_view(p)
        assert v.meta["object"] == "cube" and v.meta["elevation"] == 20.0
        # merged with the meta argument, the argument wins
        v2 = load_view(p, meta={"object": "mug", "extra": 1})
        assert v2.meta["object"] == "mug" and v2.meta["extra"] == 1 and v2.meta["elevation"] == 20.0

    def test_png_meta_K_is_default_K(self, tmp_path):
        a = picture(box=(30, 22, 50, 42))
        K = [[100.0, 0.0, 30.0], [0.0, 100.0, 20.0], [0.0, 0.0, 1.0]]
        p = tmp_path / "render.png"
        Image.fromarray(a).save(p, pnginfo=_png_bytes_with_meta(a, {"K": K}))
        v = load_view(p)
        np.testing.assert_allclose(v.K.numpy(), np.array(K))
        np.testing.assert_allclose(v.rect.numpy(), np_official_look_at(v.bbox, np.array(K)), atol=1e-12)
        # an explicit K wins over the metadata
        np.testing.assert_allclose(load_view(p, K=default_K(W, H)).K.numpy(), default_K(W, H))

    def test_corrupt_meta_chunk(self, tmp_path):
        p = tmp_path / "bad.png"
        Image.fromarray(picture()).save(p, pnginfo=_png_bytes_with_meta(picture(), "{not json"))
        with pytest.raises(ValueError, match="corrupt"):
            load_view(p)

    @staticmethod
    def _np_looked_at(rect: np.ndarray, R: np.ndarray) -> tuple[float, float]:
        v = -(rect @ R)[2]
        return math.degrees(math.asin(v[2])), math.degrees(math.atan2(v[1], v[0])) % 360.0

    def test_looked_at_viewpoint_centred(self, tmp_path):
        pose = geometry.viewpoint_to_pose(20.0, 30.0, 2.0).numpy()
        p = tmp_path / "render.png"
        Image.fromarray(picture(box=(30, 22, 50, 42))).save(p, pnginfo=_png_bytes_with_meta(None, {"pose": pose.tolist()}))
        v = load_view(p)
        lv = v.meta["looked_at_viewpoint"]
        assert lv["elevation"] == pytest.approx(20.0, abs=1e-9)
        assert lv["azimuth"] == pytest.approx(30.0, abs=1e-9)

    def test_looked_at_viewpoint_off_centre(self, tmp_path):
        pose = geometry.viewpoint_to_pose(25.0, 300.0, 2.0).numpy()
        p = tmp_path / "render.png"
        box = (55, 5, 74, 19)
        Image.fromarray(picture(box=box)).save(p, pnginfo=_png_bytes_with_meta(None, {"pose": pose.tolist()}))
        v = load_view(p)
        lv = v.meta["looked_at_viewpoint"]
        el, az = geometry.rotation_to_viewpoint(v.rect @ torch.from_numpy(pose[:3, :3]))
        assert lv["elevation"] == pytest.approx(float(el), abs=1e-9)
        assert lv["azimuth"] == pytest.approx(float(az), abs=1e-9)
        el_np, az_np = self._np_looked_at(np_official_look_at(box, default_K(W, H)), pose[:3, :3])
        assert lv["elevation"] == pytest.approx(el_np, abs=1e-9)
        assert lv["azimuth"] == pytest.approx(az_np, abs=1e-9)
        assert abs(lv["elevation"] - 25.0) > 0.5  # the look-at really changed the viewpoint
        json.dumps(v.meta)  # stays JSON-serialisable

    def test_looked_at_viewpoint_from_meta_argument_and_3x4(self):
        pose = geometry.viewpoint_to_pose(10.0, 45.0, 1.5).numpy()[:3]
        v = load_view(picture(box=(30, 22, 50, 42)), meta={"pose": pose.tolist()})
        assert v.meta["looked_at_viewpoint"]["elevation"] == pytest.approx(10.0, abs=1e-9)
        assert v.meta["looked_at_viewpoint"]["azimuth"] == pytest.approx(45.0, abs=1e-9)
        assert "looked_at_viewpoint" not in load_view(picture()).meta

    def test_bad_meta_pose(self):
        with pytest.raises(ValueError, match="pose"):
            load_view(picture(), meta={"pose": [1.0, 2.0, 3.0]})

    def test_render_like_source(self):
        a = picture(box=(10, 10, 30, 30))
        a[40:60, 50:75] = BLUE
        m = np.zeros((H, W), bool)
        m[40:60, 50:75] = True
        K = np.array([[90.0, 0.0, 40.0], [0.0, 90.0, 32.0], [0.0, 0.0, 1.0]])
        pose = geometry.viewpoint_to_pose(15.0, 0.0, 2.0).numpy()
        render = types.SimpleNamespace(image=a, mask=m, K=K, meta={"pose": pose.tolist(), "object": "x"})
        v = load_view(render)
        assert v.bbox == (50, 40, 74, 59)
        np.testing.assert_allclose(v.K.numpy(), K)
        assert v.meta["object"] == "x" and "looked_at_viewpoint" in v.meta
        el, az = geometry.rotation_to_viewpoint(v.rect @ torch.from_numpy(pose[:3, :3]))
        assert v.meta["looked_at_viewpoint"]["elevation"] == pytest.approx(float(el), abs=1e-9)


# --------------------------------------------------------------------------------------------
# load_view: bad input
# --------------------------------------------------------------------------------------------


class TestLoadViewBadInput:
    def test_empty_image(self):
        with pytest.raises(ValueError, match="no object"):
            load_view(np.full((H, W, 3), 255, np.uint8))

    def test_empty_mask(self):
        with pytest.raises(ValueError, match="no object"):
            load_view(picture(), mask=np.zeros((H, W), bool))

    def test_transparent_rgba(self):
        rgba = np.zeros((H, W, 4), np.uint8)
        with pytest.raises(ValueError, match="no object"):
            load_view(rgba)

    def test_mask_wrong_size(self):
        with pytest.raises(ValueError, match=r"70x60.*80x64"):
            load_view(picture(), mask=np.ones((60, 70), bool))

    def test_mask_wrong_ndim(self):
        with pytest.raises(ValueError, match="mask"):
            load_view(picture(), mask=np.ones((H, W, 2), bool))

    def test_mask_nan(self):
        m = np.ones((H, W))
        m[0, 0] = np.nan
        with pytest.raises(ValueError, match="mask"):
            load_view(picture(), mask=m)

    @pytest.mark.parametrize("el", [95.0, -91.0, float("nan"), float("inf")])
    def test_bad_elevation(self, el):
        with pytest.raises(ValueError, match="elevation"):
            load_view(picture(), elevation=el)

    @pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
    def test_non_finite_float_image(self, bad):
        f = picture().astype(np.float32) / 255.0
        f[3, 4, 1] = bad
        with pytest.raises(ValueError, match="image contains NaN"):
            load_view(f)

    def test_float_image_out_of_range(self):
        with pytest.raises(ValueError, match=r"\[0, 1\]"):
            load_view(picture().astype(np.float64))  # 0..255 floats
        f = picture().astype(np.float64) / 255.0
        f[0, 0, 0] = -0.2
        with pytest.raises(ValueError, match=r"\[0, 1\]"):
            load_view(f)

    @pytest.mark.parametrize("K", [np.eye(4), np.eye(3)[:2], [1.0, 2.0, 3.0]])
    def test_K_wrong_shape(self, K):
        with pytest.raises(ValueError, match=r"K must have shape \(3, 3\)"):
            load_view(picture(), K=K)

    @pytest.mark.parametrize("fx, fy", [(0.0, 100.0), (100.0, -1.0), (-100.0, 500.0)])
    def test_K_non_positive_focal(self, fx, fy):
        K = default_K(W, H)
        K[0, 0], K[1, 1] = fx, fy
        with pytest.raises(ValueError, match="positive focal"):
            load_view(picture(), K=K)

    def test_K_nan(self):
        K = default_K(W, H)
        K[0, 2] = np.nan
        with pytest.raises(ValueError, match="K"):
            load_view(picture(), K=K)

    @pytest.mark.parametrize("size", [0, 4, 256.0, True])
    def test_bad_size(self, size):
        with pytest.raises(ValueError, match="size"):
            load_view(picture(), size=size)

    @pytest.mark.parametrize("margin", [-0.1, 1.0])
    def test_bad_margin(self, margin):
        with pytest.raises(ValueError, match="margin"):
            load_view(picture(), margin=margin)

    def test_bad_array_shape(self):
        with pytest.raises(ValueError, match="image array must have shape"):
            load_view(np.zeros((H, W, 2), np.uint8))
        with pytest.raises(ValueError, match="too small"):
            load_view(np.zeros((1, W, 3), np.uint8))

    def test_object_too_small_to_hold_a_pose(self):
        img = np.full((64, 64, 3), 255, np.uint8)
        img[30:32, 30:33] = 0  # a 3x2-pixel object
        with pytest.raises(ValueError, match="only 3x2 pixels; at least 4"):
            load_view(img)
        assert load_view(img, min_object_size=3).bbox == (30, 30, 32, 31)
        with pytest.raises(ValueError, match="too small|only 1x1"):
            load_view(np.array([[[0, 0, 0], [255, 255, 255]], [[255, 255, 255], [255, 255, 255]]], np.uint8))

    def test_unsupported_source(self):
        with pytest.raises(ValueError, match="cannot load an image from dict"):
            load_view({"image": 1})


# --------------------------------------------------------------------------------------------
# View
# --------------------------------------------------------------------------------------------


class TestView:
    def _view(self):
        pose = geometry.viewpoint_to_pose(25.0, 300.0, 2.0).numpy()
        return load_view(picture(box=(55, 5, 74, 19)), elevation=12.5, meta={"pose": pose.tolist()}, name="v0")

    def test_state_round_trip_exact(self):
        v = self._view()
        tensors = v.state_tensors("ref.")
        assert set(tensors) == {"ref.image", "ref.generation_image", "ref.mask", "ref.K", "ref.rect"}
        info = json.loads(json.dumps(v.state_info()))
        w = View.from_state(tensors, info, "ref.")
        for field in ("image", "generation_image", "mask", "K", "rect"):
            a, b = getattr(v, field), getattr(w, field)
            assert a.dtype == b.dtype, field
            assert torch.equal(a, b), field
        assert w.bbox == v.bbox and isinstance(w.bbox, tuple)
        assert w.elevation == v.elevation and w.name == v.name and w.meta == v.meta

    def test_state_round_trip_through_safetensors(self):
        safetensors_torch = pytest.importorskip("safetensors.torch")
        v = self._view()
        blob = safetensors_torch.save({**v.state_tensors("a/"), **load_view(picture()).state_tensors("b/")})
        tensors = safetensors_torch.load(blob)
        w = View.from_state(tensors, json.loads(json.dumps(v.state_info())), "a/")
        assert torch.equal(w.image, v.image) and torch.equal(w.mask, v.mask) and torch.equal(w.rect, v.rect)
        assert torch.equal(w.K, v.K) and torch.equal(w.generation_image, v.generation_image)

    def test_state_round_trip_no_elevation(self):
        v = load_view(picture())
        w = View.from_state(v.state_tensors(""), json.loads(json.dumps(v.state_info())), "")
        assert w.elevation is None and w.meta == {} and w.name == v.name

    def test_with_elevation(self):
        v = load_view(picture())
        w = v.with_elevation(33)
        assert w.elevation == 33.0 and isinstance(w.elevation, float)
        assert v.elevation is None  # the original is unchanged
        assert w.with_elevation(None).elevation is None

    @pytest.mark.parametrize("el", [95.0, -91.0, float("nan")])
    def test_with_elevation_validates(self, el):
        with pytest.raises(ValueError, match="elevation"):
            load_view(picture()).with_elevation(el)


# --------------------------------------------------------------------------------------------
# lower-level helpers
# --------------------------------------------------------------------------------------------


class TestLookAtWarp:
    def test_shapes_and_side(self):
        a = picture(h=200, w=240, box=(150, 20, 209, 69))
        m = (a <= 250).any(-1)
        K = default_K(240, 200)
        look = look_at_warp(a, m, K)
        warp, wmask, rect, bbox = look.warp, look.warp_mask, look.rect, look.bbox
        S = int(max(209 - 150, 69 - 20) * 1.1)
        assert warp.shape == (S, S, 3) and warp.dtype == np.uint8
        assert wmask.shape == (S, S)
        assert bbox == (150, 20, 209, 69)
        np.testing.assert_allclose(rect.numpy(), np_official_look_at(bbox, K), atol=1e-12)

    def test_margin(self):
        a = picture(h=200, w=240, box=(70, 50, 169, 149))
        m = (a <= 250).any(-1)
        warp = look_at_warp(a, m, default_K(240, 200), margin=0.25).warp
        assert warp.shape[0] == int(99 * 1.5)

    @staticmethod
    def _spec_homography(bbox, K):
        """The look-at homography as specified, written independently of the code:
        H = K_new R K^-1, K_new = [[f_new, 0, S/2], [0, f_new, S/2]], f_new = sqrt(|d|^2 + f^2) * S / s_obj.
        Returns ``(H, S, d, f, f_new)``."""
        x1, y1, x2, y2 = bbox
        s_obj = max(x2 - x1, y2 - y1) * 1.1
        S = int(s_obj)
        d = np.array([(x1 + x2) / 2 - K[0, 2], (y1 + y2) / 2 - K[1, 2]])
        f = 0.5 * (K[0, 0] + K[1, 1])
        f_new = math.sqrt(d @ d + f * f) * S / s_obj
        K_new = np.array([[f_new, 0, S / 2], [0, f_new, S / 2], [0, 0, 1]])
        return K_new @ np_official_look_at(tuple(bbox), K) @ np.linalg.inv(K), S, d, f, f_new

    def test_homography_matches_spec(self):
        a, m = disc(h=200, w=240, centre=(170.0, 60.0), radius=25.0)
        K = np.array([[300.0, 0.0, 118.0], [0.0, 300.0, 103.0], [0.0, 0.0, 1.0]])
        look = look_at_warp(a, m, K)
        warp, wmask = look.warp, look.warp_mask
        x1, y1, x2, y2 = own_bbox(m)
        Hm, S, d, f, f_new = self._spec_homography((x1, y1, x2, y2), K)
        # the bbox centre maps to the warp centre
        c = Hm @ np.array([(x1 + x2) / 2, (y1 + y2) / 2, 1.0])
        assert c[0] / c[2] == pytest.approx(S / 2, abs=1e-9)
        # y: only up to the second-order residual of the official rotation, |v| u^2 (in focal units)
        u, v = d / f
        assert 0 < abs(c[1] / c[2] - S / 2) < abs(v) * u * u * f_new
        own_mask = cv2.warpPerspective(m.astype(np.uint8), Hm, (S, S), flags=cv2.INTER_NEAREST)
        assert (own_mask != wmask).mean() < 0.002
        comp = np.where(m[..., None], a, 255).astype(np.uint8)
        own_warp = cv2.warpPerspective(comp, Hm, (S, S), flags=cv2.INTER_LINEAR, borderValue=(255, 255, 255))
        assert np.abs(own_warp.astype(int) - warp.astype(int)).max() <= 1

    def test_homography_anisotropic_K(self):
        # the official rotation uses the mean focal (fx + fy) / 2, the homography the true K^-1
        a, m = disc(h=200, w=240, centre=(170.0, 60.0), radius=25.0)
        K = np.array([[300.0, 0.0, 118.0], [0.0, 310.0, 103.0], [0.0, 0.0, 1.0]])
        look = look_at_warp(a, m, K)
        Hm, S, _, _, _ = self._spec_homography(look.bbox, K)
        wmask = look.warp_mask
        own_mask = cv2.warpPerspective(m.astype(np.uint8), Hm, (S, S), flags=cv2.INTER_NEAREST)
        assert (own_mask != wmask).mean() < 0.002

    def test_the_look_at_names_its_cameras(self):
        a, m = disc(h=200, w=240, centre=(170.0, 60.0), radius=25.0)
        K = np.array([[300.0, 0.0, 118.0], [0.0, 300.0, 103.0], [0.0, 0.0, 1.0]])
        own = look_at_warp(a, m, K)
        S = own.warp.shape[0]
        assert own.warp_mask.shape == (S, S) and own.K[0, 2] == own.K[1, 2] == S / 2
        np.testing.assert_array_equal(own.K_source, K)  # no roll: the look-at starts from the given camera
        sized = images.look_at_warp_and_camera(a, m, K, size=64)
        np.testing.assert_array_equal(sized.warp, own.warp)
        np.testing.assert_allclose(sized.K[:2], own.K[:2] * 64 / S, rtol=1e-15)
        rolled = images.look_at_warp_and_camera(a, m, K, roll=90.0)
        assert rolled.K_source.shape == (3, 3) and rolled.K_source[0, 2] > K[0, 2]  # the turned camera's canvas
        with pytest.raises(AttributeError):
            own.warp = None

    def test_outside_mask_white(self):
        rng = np.random.default_rng(3)
        a = rng.integers(0, 200, size=(120, 140, 3), dtype=np.uint8)
        m = np.zeros((120, 140), bool)
        m[30:90, 40:100] = True
        look = look_at_warp(a, m, default_K(140, 120))
        warp, wmask = look.warp, look.warp_mask
        far = ~dilate(wmask.astype(bool), 2)
        assert far.sum() > 50
        assert (warp[far] == 255).all()


class TestScoreAndGenerationImages:
    def test_score_image_constant(self):
        warp = np.empty((50, 50, 3), np.uint8)
        warp[...] = (10, 128, 250)
        out = score_image(warp, 256)
        assert out.shape == (3, 256, 256) and out.dtype == torch.float32
        for c, val in enumerate((10, 128, 250)):
            torch.testing.assert_close(out[c], torch.full((256, 256), val / 255.0), atol=1e-6, rtol=0)

    def test_score_image_resizes_any_side(self):
        warp = np.full((300, 300, 3), 255, np.uint8)
        warp[:150] = 0  # top half black
        out = score_image(warp, 128)
        assert out.shape == (3, 128, 128)
        assert float(out[:, :60].max()) == 0.0 and float(out[:, 68:].min()) == 1.0

    @pytest.mark.parametrize("S, size, side", [(100, 256, 100), (300, 256, 220), (220, 256, 220), (256, 128, 110)])
    def test_generation_thumbnail(self, S, size, side):
        warp = np.zeros((S, S, 3), np.uint8)
        out = generation_thumbnail(warp, size)
        assert out.shape == (size, size, 3) and out.dtype == np.uint8
        dark = (out < 128).all(-1)
        x1, y1, x2, y2 = own_bbox(dark)
        assert x2 - x1 + 1 == side and y2 - y1 + 1 == side
        lo = (size - side) // 2
        assert (x1, y1) == (lo, lo)
        outside = np.ones((size, size), bool)
        outside[lo : lo + side, lo : lo + side] = False
        assert (out[outside] == 255).all()


class TestReadImage:
    def test_numpy_uint8(self):
        a = picture()
        rgb, alpha, meta, name = read_image(a)
        assert rgb.dtype == np.uint8 and rgb.shape == (H, W, 3)
        assert np.array_equal(rgb, a) and alpha is None and meta == {} and name == "image"

    def test_float_rounds(self):
        a = np.array([[[0.0, 0.5, 1.0], [0.2, 0.999, 0.001]]] * 2)
        rgb, *_ = read_image(a)
        np.testing.assert_array_equal(rgb[0], np.rint(a[0] * 255).astype(np.uint8))

    def test_rgba_numpy(self):
        rgba = np.zeros((H, W, 4), np.uint8)
        rgba[..., 3] = 7
        rgb, alpha, *_ = read_image(rgba)
        assert rgb.shape == (H, W, 3) and alpha.shape == (H, W) and (alpha == 7).all()

    def test_tensor_chw(self):
        t = torch.zeros(4, 5, 6)
        t[0] = 1.0
        t[3] = 0.5
        rgb, alpha, *_ = read_image(t)
        assert rgb.shape == (5, 6, 3) and (rgb[..., 0] == 255).all() and (rgb[..., 1] == 0).all()
        assert (alpha == 128).all()

    def test_grayscale_and_single_channel(self):
        g = np.arange(20, dtype=np.uint8).reshape(4, 5)
        for src in (g, g[..., None]):
            rgb, *_ = read_image(src)
            assert rgb.shape == (4, 5, 3) and (rgb == g[..., None]).all()

    def test_pil_modes(self):
        rgba = np.zeros((4, 5, 4), np.uint8)
        rgba[..., 3] = 200
        _, alpha, *_ = read_image(Image.fromarray(rgba, "RGBA"))
        assert (alpha == 200).all()
        la = Image.fromarray(np.full((4, 5), 80, np.uint8), "L").convert("LA")
        rgb, alpha, *_ = read_image(la)
        assert alpha is not None and (rgb == 80).all()
        _, alpha, *_ = read_image(Image.fromarray(np.full((4, 5), 80, np.uint8), "L"))
        assert alpha is None

    def test_png_file_meta(self, tmp_path):
        p = tmp_path / "x.png"
        Image.fromarray(picture()).save(p, pnginfo=_png_bytes_with_meta(None, {"a": [1, 2]}))
        rgb, alpha, meta, name = read_image(p)
        assert meta == {"a": [1, 2]} and name == "x.png" and np.array_equal(rgb, picture())

    def test_module_exports(self):
        for n in images.__all__:
            assert hasattr(images, n), n


def test_exif_orientation_is_applied(tmp_path):
    """A photo stored sideways with EXIF orientation 6 (rotate 90° clockwise to view) is read upright."""
    from PIL import Image

    a = np.full((40, 60, 3), 255, np.uint8)
    a[5:15, 10:50] = 0  # a wide bar near the top of the upright image
    stored = Image.fromarray(a).transpose(Image.Transpose.ROTATE_90)  # what the camera wrote: 60 x 40 (W x H = 40 x 60)
    exif = Image.Exif()
    exif[0x0112] = 6
    stored.save(tmp_path / "photo.jpg", exif=exif, quality=95)
    rgb, _, _, _ = read_image(tmp_path / "photo.jpg")
    assert rgb.shape[:2] == (40, 60)
    assert rgb[10, 30].max() < 60 and rgb[30, 30].min() > 200


def test_a_photos_exif_focal_length_gives_its_intrinsics(tmp_path):
    """Known answer: a 35 mm-equivalent 28 mm lens on a 400 x 300 photo has f = 28 / 43.2666 × 500 px."""
    from PIL import Image

    from gen2sm.images import exif_intrinsics

    a = np.full((300, 400, 3), 255, np.uint8)
    a[100:200, 150:260] = 90
    exif = Image.Exif()
    exif.get_ifd(0x8769)[0xA405] = 28
    Image.fromarray(a).save(tmp_path / "phone.jpg", exif=exif.tobytes(), quality=95)
    Image.fromarray(a).save(tmp_path / "plain.jpg", quality=95)
    f = 28.0 / math.hypot(36.0, 24.0) * 500.0
    v = load_view(tmp_path / "phone.jpg")
    np.testing.assert_allclose(v.original["K"], [[f, 0, 200.0], [0, f, 150.0], [0, 0, 1]], atol=1e-9)
    assert v.meta["K_from"] == "exif"
    np.testing.assert_allclose(load_view(tmp_path / "plain.jpg").original["K"], default_K(400, 300), atol=1e-12)
    given = np.array([[300.0, 0, 200], [0, 300.0, 150], [0, 0, 1]])
    np.testing.assert_allclose(load_view(tmp_path / "phone.jpg", K=given).original["K"], given)  # an explicit K wins
    with Image.open(tmp_path / "plain.jpg") as img:
        assert exif_intrinsics(img, 400, 300) is None
