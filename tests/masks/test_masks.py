"""Automatic object masks: GrabCut on renders composited onto textured backgrounds (IoU against the
true mask), every refusal, the load_view default, the rembg plugin with a stand-in session, and the
CLI's --ref-mask auto / --save-masks and its one-line refusal."""

import dataclasses
import json
import os

import numpy as np
import pytest
from PIL import Image

from gen2sm.data.backgrounds import composite, textured_background
from gen2sm.images import load_view
from gen2sm.masks import GrabCutMasker, MaskRefused, RembgMasker, build_masker, check_mask, plain_background

os.environ.setdefault("PYOPENGL_PLATFORM", "egl")


def _composited(seeds, size=160, seed=0):
    """(image without alpha, true mask, render) of procedural objects composited onto textured backgrounds."""
    pytest.importorskip("pyrender")
    from gen2sm.data.synthetic import Renderer, procedural_object

    rng = np.random.default_rng(seed)
    out = []
    for s in seeds:
        with Renderer(procedural_object(s), size=size) as renderer:
            r = renderer.render(rng.uniform(0, 50), rng.uniform(0, 360))
        for kind in ("noise", "stripes"):
            out.append((composite(r, textured_background(kind, rng, size)), r.mask, r))
    return out


def test_backgrounds_are_seeded_and_checked():
    a, b = (textured_background("photo", np.random.default_rng(1), 32) for _ in range(2))
    assert a.shape == (32, 32, 3) and a.dtype == np.uint8 and np.array_equal(a, b)
    with pytest.raises(ValueError, match="unknown background"):
        textured_background("sky", np.random.default_rng(1), 32)


def _iou(a, b):
    return float((a & b).sum() / (a | b).sum())


def test_grabcut_finds_held_out_objects_on_textured_backgrounds():
    ious = [_iou(GrabCutMasker()(img), truth) for img, truth, _ in _composited(range(910000, 910004))]
    assert np.mean(ious) >= 0.85 and min(ious) >= 0.6, [round(i, 3) for i in ious]


def test_grabcut_is_deterministic_and_keeps_the_resolution():
    (img, truth, _), _ = _composited([910010])
    a, b = GrabCutMasker()(img), GrabCutMasker()(img)
    assert a.shape == truth.shape and a.dtype == bool and np.array_equal(a, b)
    big = np.asarray(Image.fromarray(img).resize((480, 480), Image.NEAREST))  # shrunk for GrabCut, back to 480
    assert GrabCutMasker()(big).shape == (480, 480)


def _scene(size, objects, seed=0):
    """A noisy image: a background colour and filled ``(colour, mask)`` layers in order (later ones in front)."""
    rng = np.random.default_rng(seed)
    img = np.empty((size, size, 3), np.float64)
    img[:] = (40, 120, 200)
    for colour, m in objects:
        img[m] = colour
    return np.clip(img + rng.normal(0, 6, img.shape), 0, 255).astype(np.uint8)


def test_grabcut_separates_the_object_from_a_salient_subject_behind_it():
    # a portrait-like background: a large subject (a disc touching the bottom, unlike the border's colour)
    # with the object in front of it; the border seed takes both, a centred box only the object
    yy, xx = np.mgrid[:160, :160]
    subject = ((yy - 110) ** 2 + (xx - 80) ** 2 <= 70**2)
    obj = (np.abs(yy - 80) <= 22) & (np.abs(xx - 80) <= 18)
    img = _scene(160, [((200, 170, 140), subject), ((150, 40, 160), obj)])
    masker = GrabCutMasker()
    border_only = GrabCutMasker(boxes=())(img)
    assert _iou(border_only, obj) < 0.5  # the subject is taken with the object
    found = masker(img)
    assert _iou(found, obj) > 0.9
    candidates = masker.candidates(img)
    assert candidates[0][0] is None and [c for c, _ in candidates[1:]] == list(masker.boxes)


def test_grabcut_keeps_the_whole_object_when_the_boxes_would_cut_it():
    # an object larger than the tightest boxes, with a part coloured like the background: the boxes cut
    # it, the border seed does not, and its candidate is kept (no box beats it by prefer_border_by)
    yy, xx = np.mgrid[:160, :160]
    body = (np.abs(yy - 80) <= 55) & (np.abs(xx - 80) <= 60)
    part = body & (xx > 118)
    img = _scene(160, [((170, 60, 60), body), ((60, 150, 60), part)], seed=1)
    found = GrabCutMasker()(img)
    assert _iou(found, body) > 0.95
    tight = GrabCutMasker(boxes=(0.34,), prefer_border_by=10.0).candidates(img)[1][1]
    assert _iou(tight, body) < _iou(found, body)  # what keeping the border seed saved


def test_grabcut_passes_over_candidates_that_run_into_the_frame():
    # a box seed's candidate that reaches the background frame scores best (the scene around the object),
    # yet the one inside the frame is kept; when every candidate reaches it, the best-scoring one is
    masker = GrabCutMasker(border=0.03)
    inner, edge, frame = np.zeros((100, 100), bool), np.zeros((100, 100), bool), np.zeros((100, 100), bool)
    inner[30:70, 30:70], edge[2:70, 30:70], frame[8:70, 30:70] = True, True, True  # frame 3 px + 2: rows < 5 reach it
    assert masker.reaches_frame(edge) and not masker.reaches_frame(frame) and not masker.reaches_frame(inner)
    assert masker.choose([(None, edge), (0.05, edge), (0.2, inner)], [0.9, 0.95, 0.5]) == 2
    assert masker.choose([(None, edge), (0.05, edge), (0.2, frame)], [0.9, 0.95, 0.5]) == 2  # 8 px from the edge: inside
    assert masker.choose([(None, edge), (0.05, edge)], [0.9, 0.95]) == 1  # all reach it: the best
    assert masker.choose([(None, inner), (0.05, edge), (0.2, inner)], [0.5, 0.95, 0.52]) == 0  # within the margin
    with pytest.raises(ValueError, match="one score per candidate"):
        masker.choose([(None, inner)], [0.5, 0.6])
    from gen2sm.masks import border_sides

    assert [border_sides(m, 5) for m in (inner, edge, frame)] == [0, 1, 0] and border_sides(np.ones((4, 4), bool)) == 4
    with pytest.raises(ValueError, match="margin"):
        border_sides(inner, 0)


def test_grabcut_keeps_a_clean_whole_object_over_a_part_a_tight_box_cut_off():
    # the border seed found the whole object, cleanly (its surroundings unlike it); a tight box found only a
    # distinctly coloured part of it, whose surroundings (the rest of the object) are even more unlike it
    whole, part, other = np.zeros((100, 100), bool), np.zeros((100, 100), bool), np.zeros((100, 100), bool)
    whole[20:80, 30:70], part[20:35, 30:70], other[40:60, 35:60] = True, True, True
    masker = GrabCutMasker()
    found = [(None, whole), (0.28, part)]
    assert masker.choose(found, [0.85, 0.95]) == 0  # a part of the clean whole
    assert GrabCutMasker(clean=None).choose(found, [0.85, 0.95]) == 1  # without the rule the part wins
    assert masker.choose(found, [0.75, 0.95]) == 1  # the border seed's candidate is not clean: no rule
    assert GrabCutMasker(part_area=0.2).choose(found, [0.85, 0.95]) == 1  # the part is 25% of the whole: not "smaller"
    big = np.zeros((100, 100), bool)
    big[15:85, 25:75] = True  # not inside the whole: not a part of it
    assert masker.choose([(None, whole), (0.05, big)], [0.85, 0.95]) == 1
    for bad in ({"clean": 1.5}, {"part_share": 0.0}, {"part_area": 2.0}):
        with pytest.raises(ValueError):
            GrabCutMasker(**bad)
    assert GrabCutMasker().identity()["clean"] == 0.8


def test_separation_scores_a_mask_by_its_surroundings():
    from gen2sm.masks.grabcut import separation

    img = _scene(80, [((230, 230, 230), _disc(80, 80, 40, 40, 20))])
    exact = separation(img, _disc(80, 80, 40, 40, 20))
    assert exact > 0.9 and separation(img, _disc(80, 80, 40, 55, 20)) < exact - 0.3
    assert separation(img, np.ones((80, 80), bool)) == -1.0  # no outside band
    for bad in ({"boxes": (0.5,)}, {"ring": 0.0}, {"prefer_border_by": -1.0}):
        with pytest.raises(ValueError):
            GrabCutMasker(**bad)


def test_grabcut_on_the_photo_background_beats_the_border_seed_alone():
    # held-out objects on crops of the portrait (the hard background: benchmarks/masks.py measures 40 of them)
    pytest.importorskip("pyrender")
    from gen2sm.data.synthetic import Renderer, procedural_object

    rng, found, border = np.random.default_rng(11), [], []
    for s in range(910050, 910058):
        with Renderer(procedural_object(s), size=128) as renderer:
            r = renderer.render(rng.uniform(0, 50), rng.uniform(0, 360))
        img = composite(r, textured_background("photo", rng, 128))
        found.append(_iou(GrabCutMasker()(img), r.mask))
        try:
            border.append(_iou(GrabCutMasker(boxes=())(img), r.mask))
        except MaskRefused:
            border.append(0.0)
    assert np.mean(found) >= 0.7 and np.mean(found) > np.mean(border) + 0.05, (np.round(found, 2), np.round(border, 2))


def _disc(h, w, cy, cx, r):
    yy, xx = np.mgrid[:h, :w]
    return (yy - cy) ** 2 + (xx - cx) ** 2 <= r * r


def test_check_mask_refuses_each_meaningless_mask_and_keeps_the_largest_component():
    with pytest.raises(MaskRefused, match="found no object"):
        check_mask(np.zeros((50, 50), bool), "a.jpg")
    with pytest.raises(MaskRefused, match="covers 97% of the image"):
        check_mask(np.ones((50, 50), bool) & ~_disc(50, 50, 25, 25, 5), "a.jpg")
    band = np.zeros((50, 50), bool)
    band[20:30, :] = True  # touches the left and the right sides
    with pytest.raises(MaskRefused, match="touches 2 sides"):
        check_mask(band, "a.jpg")
    two = _disc(60, 60, 20, 15, 8) | _disc(60, 60, 40, 45, 7)
    with pytest.raises(MaskRefused, match="several similar-sized objects"):
        check_mask(two, "a.jpg")
    speck = _disc(60, 60, 30, 30, 12)
    speck[2:4, 50:52] = True
    kept = check_mask(speck, "a.jpg")
    assert np.array_equal(kept, _disc(60, 60, 30, 30, 12))  # the speck is dropped
    edge = _disc(60, 60, 30, 5, 10)  # cut off by one side only: allowed
    assert check_mask(edge).sum() == edge.sum()
    with pytest.raises(MaskRefused) as info:
        check_mask(two, "a.jpg")
    assert "\n" not in str(info.value) and "a.jpg" in str(info.value) and "--ref-mask" in str(info.value)


def test_a_photo_of_clutter_with_no_object_is_refused():
    rng = np.random.default_rng(3)
    clutter = (rng.random((120, 160, 3)) * 255).astype(np.uint8)
    with pytest.raises(MaskRefused):
        load_view(clutter)


def test_load_view_picks_the_mask_by_what_the_image_has(tmp_path):
    (img, truth, render), _ = _composited([910020])
    view = load_view(img)  # no alpha, no white background: automatic
    assert view.original["mask_method"] == "grabcut" and _iou(view.original["mask"], truth) > 0.8
    white = load_view(render.image)
    assert white.original["mask_method"] == "white background" and np.array_equal(white.original["mask"], truth)
    rgba = np.concatenate([img, (truth * 255).astype(np.uint8)[..., None]], -1)
    assert load_view(rgba).original["mask_method"] == "alpha"
    assert load_view(img, mask=truth).original["mask_method"] == "given"
    assert load_view(render.image, mask="auto").original["mask_method"] == "grabcut"
    assert plain_background(render.image) and not plain_background(img)
    with pytest.raises(ValueError, match="unknown masker"):
        build_masker("sam")


class _StandInSession:
    """rembg's session interface: predict(PIL image) -> [L-mode PIL mask]."""

    def __init__(self, mask):
        self.mask, self.calls = mask, 0

    def predict(self, image):
        self.calls += 1
        assert image.size == (self.mask.shape[1], self.mask.shape[0])
        return [Image.fromarray((self.mask * 200).astype(np.uint8), mode="L")]


def test_rembg_plugin_thresholds_its_sessions_mask_and_never_downloads(tmp_path):
    truth = _disc(64, 64, 30, 34, 14)
    session = _StandInSession(truth)
    masker = RembgMasker(session=session)
    got = masker(np.zeros((64, 64, 3), np.uint8))
    assert np.array_equal(got, truth) and session.calls == 1
    assert load_view(np.zeros((64, 64, 3), np.uint8), mask=masker).original["mask_method"] == "rembg"
    with pytest.raises(MaskRefused, match="found no object"):  # 200/255 is under a threshold of 0.9
        RembgMasker(session=session, threshold=0.9)(np.zeros((64, 64, 3), np.uint8))
    with pytest.raises(MaskRefused, match="rembg mask found no object"):
        RembgMasker(session=_StandInSession(np.zeros((64, 64), bool)))(np.zeros((64, 64, 3), np.uint8))
    with pytest.raises(ValueError, match="never downloads"):
        RembgMasker()
    with pytest.raises(ValueError, match="does not exist"):
        RembgMasker(model_path=tmp_path / "u2net.onnx")


def test_cli_refuses_a_bad_mask_in_one_line_before_loading_a_model(tmp_path, capsys):
    from gen2sm.cli import main

    rng = np.random.default_rng(4)
    Image.fromarray((rng.random((96, 128, 3)) * 255).astype(np.uint8)).save(tmp_path / "clutter.jpg")
    (img, _, _), _ = _composited([910030])
    Image.fromarray(img).save(tmp_path / "object.png")
    # backbone=zero123_xl with a path that does not exist: it is never built, the mask is refused first
    rc = main(["estimate", str(tmp_path / "object.png"), str(tmp_path / "clutter.jpg"), "backbone=zero123_xl",
               "backbone.path=/nonexistent", "--quiet"])
    err = capsys.readouterr().err
    assert rc == 2 and "clutter.jpg" in err and "mask" in err and err.count("\n") == 1


def test_cli_save_masks_writes_the_masks_used(tmp_path, capsys):
    from gen2sm.cli import main
    from gen2sm.data.synthetic import save_render

    pytest.importorskip("pyrender")
    from gen2sm.data.synthetic import Renderer, procedural_object

    rng, renders = np.random.default_rng(5), []
    with Renderer(procedural_object(910040), size=160) as renderer:
        for name, (el, az) in zip(("ref", "query"), ((25.0, 30.0), (35.0, 80.0))):
            r = renderer.render(el, az)
            img = composite(r, textured_background("noise", rng, 160))
            save_render(dataclasses.replace(r, image=img), tmp_path / f"{name}.png")  # the oracle reads the PNG's viewpoint
            renders.append((img, r.mask, r))
    rc = main(["estimate", str(tmp_path / "ref.png"), str(tmp_path / "query.png"), "--save-masks", str(tmp_path / "masks"),
               "--json", "--quiet", "backbone=oracle", "backbone.mesh=procedural:910040", "backbone.render_size=64",
               "backbone.resolution=16", "score=one_side", "search=grid", "--ref-mask", "auto", "--query-mask", "auto",
               "--ref-elevation", "25", "--query-elevation", "35"])
    assert rc == 0 and json.loads(capsys.readouterr().out)["query"]
    for name, (_, truth, _) in zip(("ref", "query"), renders):
        saved = np.asarray(Image.open(tmp_path / "masks" / f"{name}_mask.png"))
        assert saved.dtype == np.uint8 and saved.shape == truth.shape and set(np.unique(saved)) <= {0, 255}
        assert _iou(saved == 255, truth) > 0.8


# -- the masker config group -----------------------------------------------------------------------------------


def _stand_in_rembg(monkeypatch, mask):
    """rembg and onnxruntime as stand-ins: one session class named ``u2net`` whose sessions record the model file
    they were made to read (rembg's own ``download_models`` would download: here it fails)."""
    import sys
    import types

    made = []

    class U2netSession:
        def __init__(self, model_name, sess_opts, *args, **kwargs):
            self.model_name, self.path, self.calls = model_name, self.download_models(*args, **kwargs), 0
            made.append(self)

        @classmethod
        def download_models(cls, *args, **kwargs):
            raise AssertionError("rembg would download or look in its home folder")

        @classmethod
        def name(cls, *args, **kwargs):
            return "u2net"

        def predict(self, image):
            self.calls += 1
            return [Image.fromarray((mask * 200).astype(np.uint8), mode="L")]

    class SessionOptions:
        inter_op_num_threads = intra_op_num_threads = 0

    rembg, sessions, ort = types.ModuleType("rembg"), types.ModuleType("rembg.sessions"), types.ModuleType("onnxruntime")
    sessions.sessions_class, rembg.sessions, ort.SessionOptions = [U2netSession], sessions, SessionOptions
    for name, module in (("rembg", rembg), ("rembg.sessions", sessions), ("onnxruntime", ort)):
        monkeypatch.setitem(sys.modules, name, module)
    return made


def test_the_masker_group_builds_rembg_from_its_model_file_and_changes_no_environment(tmp_path, monkeypatch):
    from gen2sm.config import compose, instantiate_node
    from gen2sm.masks import Masker

    truth = _disc(64, 64, 30, 34, 14)
    made = _stand_in_rembg(monkeypatch, truth)
    model = tmp_path / "u2net.onnx"
    model.write_bytes(b"onnx")
    environment = dict(os.environ)
    masker = instantiate_node(compose(None, ["masker=rembg", f"masker.model_path={model}", "masker.threshold=0.5"]), "masker", Masker)
    assert isinstance(masker, RembgMasker) and masker.identity() == {"name": "rembg", "model": "u2net.onnx", "threshold": 0.5}
    assert len(made) == 1 and made[0].model_name == "u2net" and made[0].path == str(model.resolve())  # that very file
    assert dict(os.environ) == environment  # no U2NET_HOME (nor anything else) set for the process
    view = load_view(np.zeros((64, 64, 3), np.uint8), mask="auto", masker=masker)  # "auto": the configured masker
    assert view.original["mask_method"] == "rembg" and np.array_equal(view.original["mask"], truth)
    assert load_view(np.zeros((64, 64, 3), np.uint8), masker=masker).original["mask_method"] == "rembg"  # the default's fallback too
    other = tmp_path / "mystery.onnx"
    other.write_bytes(b"onnx")
    with pytest.raises(ValueError, match="rembg knows no model 'mystery'"):
        RembgMasker(model_path=other)
    with pytest.raises(ValueError, match="needs model_path"):  # masker=rembg without its file
        instantiate_node(compose(None, ["masker=rembg"]), "masker", Masker)
    with pytest.raises(ValueError, match="masker must be a gen2sm.masks.Masker"):
        load_view(np.zeros((64, 64, 3), np.uint8), mask="auto", masker="rembg")


def test_the_default_masker_is_grabcut_with_its_defaults_everywhere():
    from gen2sm.config import compose, instantiate_node
    from gen2sm.masks import MASKERS, Masker

    assert MASKERS == ("grabcut", "rembg")
    configured = instantiate_node(compose(None), "masker", Masker)  # masker=grabcut, the primary config's default
    for built in (configured, build_masker("grabcut"), build_masker()):
        assert type(built) is GrabCutMasker and built.identity() == GrabCutMasker().identity()
    assert build_masker("grabcut", iterations=3).identity()["iterations"] == 3
    (img, _, _), _ = _composited([910020])
    masks = [load_view(img, mask="auto", masker=m).original["mask"] for m in (None, configured)]
    assert np.array_equal(masks[0], masks[1]) and np.array_equal(masks[0], GrabCutMasker()(img))  # bit-identical


def test_the_estimator_keeps_the_configured_masker():
    from gen2sm import Gen2SM

    est = Gen2SM.from_config("fast", ["backbone=tiny_random", "masker=grabcut", "masker.iterations=2"])
    assert isinstance(est.masker, GrabCutMasker) and est.masker.iterations == 2
    mine = GrabCutMasker(iterations=3)
    assert Gen2SM.from_config("fast", ["backbone=tiny_random"], masker=mine).masker is mine


def test_cli_ref_mask_auto_uses_the_configured_masker(tmp_path, monkeypatch, capsys):
    from gen2sm.cli import main

    made = _stand_in_rembg(monkeypatch, _disc(96, 96, 48, 48, 20))
    model = tmp_path / "u2net.onnx"
    model.write_bytes(b"onnx")
    rng = np.random.default_rng(6)
    for name in ("ref", "query"):
        Image.fromarray((rng.random((96, 96, 3)) * 255).astype(np.uint8)).save(tmp_path / f"{name}.png")
    # backbone=zero123_xl with a path that does not exist: the images are masked (and said so) before it fails
    rc = main(["estimate", str(tmp_path / "ref.png"), str(tmp_path / "query.png"), "--ref-mask", "auto", "--query-mask", "auto",
               "--ref-elevation", "30", "masker=rembg", f"masker.model_path={model}", "backbone=zero123_xl", "backbone.path=/nonexistent"])
    err = capsys.readouterr().err
    assert rc == 2 and "ref.png: mask from rembg" in err and "query.png: mask from rembg" in err
    assert len(made) == 1 and made[0].calls == 2  # one session, both images
