"""generator=files: the views.json format, its errors, framing, the oracle's reading of declared viewpoints."""

import json
import math

import numpy as np
import pytest
import torch
from PIL import Image

from gen2sm import geometry
from gen2sm.generators import FilesGenerator, frame_views, write_views
from gen2sm.generators.base import declared_meta
from gen2sm.generators.files import read_views
from gen2sm.generators.layouts import zero123plus_viewpoints


class _Scorer:
    """The least a generator needs of the scoring backbone: its image size."""

    class capabilities:  # noqa: N801
        image_size = 64


def _disc(size=48, centre=(24, 24), radius=10, background=255, rgba=False):
    yy, xx = np.mgrid[:size, :size]
    inside = (yy - centre[1]) ** 2 + (xx - centre[0]) ** 2 <= radius**2
    img = np.full((size, size, 3), background, np.uint8)
    img[inside] = (200, 40, 40)
    if rgba:
        return np.dstack([img, (inside * 255).astype(np.uint8)])
    return img


def _folder(tmp_path, views, images=None, **top):
    tmp_path.mkdir(parents=True, exist_ok=True)
    for i, v in enumerate(views):
        if isinstance(v, dict) and "image" in v and (images is None or i < len(images)):
            arr = _disc() if images is None else images[i]
            Image.fromarray(arr).save(tmp_path / v["image"])
    (tmp_path / "views.json").write_text(json.dumps({"views": views, **top}))
    return tmp_path


def test_read_views_and_write_views_round_trip(tmp_path):
    imgs = torch.rand(3, 3, 16, 16)
    write_views(tmp_path, imgs, [10.0, -20.0, 30.0], [0.0, 90.0, 400.0], framed=True, fov=30.0, license="MIT")
    v = read_views(tmp_path)
    assert v["framed"] and v["fov"] == 30.0 and v["license"] == "MIT" and v["alpha"] is None
    assert v["elevation"].tolist() == [10.0, -20.0, 30.0] and v["azimuth"].tolist() == [0.0, 90.0, 400.0]
    assert torch.equal((v["images"] * 255).round().to(torch.uint8), (imgs * 255).round().to(torch.uint8))
    out = FilesGenerator(tmp_path).generate(_Scorer(), None, 30.0)
    assert out.images.shape == (3, 3, 64, 64) and out.azimuth.tolist() == [0.0, 90.0, 40.0]  # azimuth wrapped to [0, 360)
    assert out.meta == [{"declared": True}] * 3  # a reference without a known true viewpoint


@pytest.mark.parametrize(
    "views,top,match",
    [
        ([], {}, "lists no views"),
        ([{"image": "000.png", "elev": 10.0, "azimuth": 0.0}], {}, r"exactly the keys \['image', 'elevation', 'azimuth'\]"),
        ([{"image": "000.png", "elevation": 10.0, "azimuth": 0.0, "roll": 3.0}], {}, "exactly the keys"),
        ([{"image": "000.png", "elevation": "ten", "azimuth": 0.0}], {}, "finite number of degrees"),
        ([{"image": "000.png", "elevation": 120.0, "azimuth": 0.0}], {}, "absolute elevation in degrees"),
        ([{"image": "001.png", "elevation": 10.0, "azimuth": 0.0}], {"missing": True}, "does not exist"),
        ([{"image": "000.png", "elevation": 10.0, "azimuth": 0.0}], {"fov": 0}, "field of view"),
        ([{"image": "000.png", "elevation": 10.0, "azimuth": 0.0}], {"units": "radians"}, "unknown keys"),
    ],
)
def test_bad_folders_get_one_line_errors(tmp_path, views, top, match):
    missing = top.pop("missing", False)
    _folder(tmp_path, views, images=[] if missing else None, **top)
    with pytest.raises(ValueError, match=match) as info:
        FilesGenerator(tmp_path).generate(_Scorer(), None, 30.0)
    assert "\n" not in str(info.value)


def test_missing_folder_json_and_mismatched_sizes(tmp_path):
    with pytest.raises(ValueError, match="is not a folder"):
        read_views(tmp_path / "nope")
    with pytest.raises(ValueError, match="has no views.json"):
        read_views(tmp_path)
    (tmp_path / "views.json").write_text("{not json")
    with pytest.raises(ValueError, match="not valid JSON"):
        read_views(tmp_path)
    (tmp_path / "views.json").write_text(json.dumps([1, 2]))
    with pytest.raises(ValueError, match="must be an object with a 'views' list"):
        read_views(tmp_path)
    views = [{"image": "000.png", "elevation": 0.0, "azimuth": 0.0}, {"image": "001.png", "elevation": 0.0, "azimuth": 9.0}]
    _folder(tmp_path, views, images=[_disc(48), _disc(40, (20, 20))])
    with pytest.raises(ValueError, match="is 40x40 but the first view is 48x48"):
        read_views(tmp_path)
    (tmp_path / "001.png").write_bytes(b"not a png")
    with pytest.raises(ValueError, match="cannot read image"):
        read_views(tmp_path)


def test_frame_views_centres_the_object_and_turns_the_viewpoint_like_the_look_at():
    # an object right of and below the centre: after framing it is centred, and the declared viewpoint
    # is turned by the look-at rotation towards it (the rotation load_view applies to a query)
    img = _disc(64, centre=(44, 40), radius=8)
    x = torch.from_numpy(img).permute(2, 0, 1)[None].float() / 255
    framed, el, az = frame_views(x, [20.0], [30.0], fov=40.0, size=32)
    m = (framed[0] < 0.9).any(0).nonzero().float()
    assert abs(float(m[:, 0].mean()) - 15.5) < 1.0 and abs(float(m[:, 1].mean()) - 15.5) < 1.0
    from gen2sm.generators.base import fov_intrinsics

    ys, xs = np.nonzero((img < 250).any(-1))
    rect = geometry.look_at_rotation((xs.min(), ys.min(), xs.max(), ys.max()), fov_intrinsics(40.0, 64))
    want = geometry.rotation_to_viewpoint(rect @ geometry.viewpoint_to_rotation(20.0, 30.0))
    assert abs(float(el[0]) - float(want[0])) < 1e-9 and abs(float(az[0]) - float(want[1])) < 1e-9
    # the camera turns down and right towards the object (OpenCV: x right, y down). Pointing the optical
    # axis lower is the axis of a camera looking at the centre from higher up: the elevation grows; turning
    # right is clockwise seen from +z (for a camera looking along +x with +z up, right is -y): the azimuth drops
    assert float(el[0]) > 20.0 and float(geometry.azimuth_difference(az[0], 30.0)) < 0.0
    # a centred object keeps its viewpoint
    _, el0, az0 = frame_views(torch.from_numpy(_disc(64, (32, 32), 8)).permute(2, 0, 1)[None].float() / 255, [20.0], [30.0],
                              fov=40.0, size=32)
    assert abs(float(el0[0]) - 20.0) < 0.6 and abs(float(az0[0]) - 30.0) < 0.6


def test_frame_views_uses_the_alpha_and_never_refuses_noise():
    rgba = _disc(48, centre=(30, 20), radius=6, background=127, rgba=True)
    x = torch.from_numpy(rgba[..., :3]).permute(2, 0, 1)[None].float() / 255
    framed, _, _ = frame_views(x, [0.0], [0.0], fov=30.0, size=32, alpha=torch.from_numpy(rgba[..., 3])[None].float() / 255)
    corners = framed[0][:, [0, 0, -1, -1], [0, -1, 0, -1]]
    assert bool((corners > 0.95).all())  # the grey background is gone: on white (127/255 = 0.5 before)
    noise = torch.rand(2, 3, 40, 40, generator=torch.Generator().manual_seed(0))
    framed, el, az = frame_views(noise, [10.0, 20.0], [0.0, 90.0], fov=30.0, size=32, background=127)
    assert framed.shape == (2, 3, 32, 32) and torch.isfinite(framed).all()


def test_declared_meta_places_views_in_the_reference_frame():
    class Ref:
        meta = {"looked_at_viewpoint": {"elevation": 25.0, "azimuth": 300.0}, "viewpoint": {"radius": 2.0}}

    m = declared_meta(Ref(), [20.0, -10.0], [30.0, 90.0])
    assert m[0]["looked_at_viewpoint"] == {"elevation": 20.0, "azimuth": 330.0}
    assert m[1]["looked_at_viewpoint"] == {"elevation": -10.0, "azimuth": 30.0} and m[1]["viewpoint"]["radius"] == 2.0


# -- with the exact oracle -----------------------------------------------------------------------------


@pytest.fixture(scope="module")
def oracle():
    pytest.importorskip("pyrender")
    from gen2sm.backbones.oracle import OracleBackbone

    return OracleBackbone("procedural:1", resolution=16, render_size=96, lighting="flat", latent_scale=0.16)


def _reference(oracle, el, az):
    from gen2sm import load_view

    ref = load_view(oracle.renderer.render(el, az, 1.8))
    return ref.with_elevation(ref.meta["looked_at_viewpoint"]["elevation"])


def _zero123plus_folder(oracle, ref, folder, elevation_sign=1.0, azimuth_sign=1.0, unit=1.0):
    """Exact renders at Zero123++ v1.2's six viewpoints, written with a views.json (and no PNG metadata)."""
    el, az = zero123plus_viewpoints("v1.2")
    cond = oracle.encode(ref.image[None], [ref.meta])
    out = oracle.generate_at(cond, ref.elevation, el, az)
    return write_views(folder, out.images, elevation_sign * el * unit, azimuth_sign * az * unit, framed=False,
                       fov=None)


def _two_side_terms_at(oracle, state, query, el, az):
    """Each intermediate view's two-side loss at one candidate (the truth: zero for exact views)."""
    from gen2sm.scores import TwoSideScore

    f = TwoSideScore(generator=FilesGenerator(state.info["generator"]["path"]), n_samples=1).objective(oracle, state, query)
    return torch.stack([f(torch.tensor([el]), torch.tensor([az]), terms=[i])[0] for i in range(f.n_terms)])


def test_declared_viewpoints_are_what_the_oracle_scores_and_a_wrong_convention_is_caught(oracle, tmp_path):
    from gen2sm import load_view
    from gen2sm.scores import TwoSideScore

    ref = _reference(oracle, 30.0, 20.0)
    q = load_view(oracle.renderer.render(40.0, 20.0 + 130.0, 1.8))
    q_el, q_az = q.meta["looked_at_viewpoint"]["elevation"], (q.meta["looked_at_viewpoint"]["azimuth"] - ref.meta["looked_at_viewpoint"]["azimuth"]) % 360
    results = {}
    for name, kw in {"right": {}, "azimuth sign": {"azimuth_sign": -1.0}, "elevation sign": {"elevation_sign": -1.0},
                     "radians": {"unit": math.pi / 180.0}}.items():
        folder = _zero123plus_folder(oracle, ref, tmp_path / name.replace(" ", "_"), **kw)
        assert "gen2sm" not in Image.open(folder / "000.png").info  # no metadata: the declared viewpoints are all there is
        state = TwoSideScore(generator=FilesGenerator(folder), n_samples=1).prepare_reference(oracle, ref, ref.elevation)
        results[name] = _two_side_terms_at(oracle, state, q, q_el, q_az)
    right = results.pop("right")
    print({k: [round(float(x), 6) for x in v] for k, v in {"right": right, **results}.items()})
    # the views fit the truth when the convention is right (up to resampling), and a flipped sign or radians do not
    for name, terms in results.items():
        assert float(terms.sum()) > 8.0 * float(right.sum()), name


def test_exact_zero123plus_views_from_files_recover_held_out_poses(oracle, tmp_path):
    """Acceptance: exact renders at Zero123++'s six viewpoints, read by generator=files, the oracle as scorer."""
    from gen2sm import Gen2SM, load_view
    from gen2sm.config import compose, instantiate_node
    from gen2sm.data.pairs import synthetic_pairs
    from gen2sm.scores import TwoSideScore
    from gen2sm.search.base import SearchStrategy

    pairs = synthetic_pairs(["procedural:1"], queries_per_object=3, seed=19)  # held out: seed fixed before results were seen
    search = instantiate_node(compose("light"), "search", SearchStrategy)
    errors = []
    for i, pair in enumerate(pairs):
        ref = _reference(oracle, *pair.reference[:2])
        folder = _zero123plus_folder(oracle, ref, tmp_path / f"ref{i}")
        est = Gen2SM(oracle, TwoSideScore(generator=FilesGenerator(folder), n_samples=1), search, progress=False)
        state = est.prepare_reference(ref)
        assert state.n_views == 6 and state.generator["class"].endswith("FilesGenerator")
        pose = est.estimate(state, load_view(oracle.renderer.render(*pair.query)))
        errors.append(float(geometry.rotation_error(pose.rotation, pair.gt_rotation())))
        assert pose.licenses["generator"].startswith("unknown") and pose.to_dict()["licenses"] == pose.licenses
    assert max(errors) < 3.0, errors
    # the trivial baselines on the same pairs: "no change" errs by the viewpoint change itself (27-158 degrees), and a
    # random azimuth at the true elevation falls within 3 degrees one time in 60
    from gen2sm.eval.metrics import random_azimuth_errors
    from gen2sm.eval.synthetic import viewpoint_change

    no_change = [viewpoint_change(p) for p in pairs]
    chance = [float((random_azimuth_errors(p.reference[0], p.query[0], p.gt_rotation(), 720, upright="image") < 3.0).double().mean())
              for p in pairs]
    print({"errors": errors, "no_change": no_change, "random_azimuth_within_3": chance})
    assert min(no_change) > 20.0 and max(chance) < 0.05


def test_an_exported_state_read_back_gives_the_same_estimate(oracle, tmp_path):
    from gen2sm import Gen2SM, load_view
    from gen2sm.generators import BackboneGenerator
    from gen2sm.scores import TwoSideScore
    from gen2sm.search import Chain, GridSearch

    ref = _reference(oracle, 25.0, 0.0)
    query = load_view(oracle.renderer.render(35.0, 200.0, 1.8))
    search = Chain([GridSearch()])
    made = Gen2SM(oracle, TwoSideScore(generator=BackboneGenerator(n_views=6), n_samples=1), search, progress=False)
    state = made.prepare_reference(ref)
    folder = state.export_views(tmp_path / "views")
    assert read_views(folder)["framed"] is True
    read = Gen2SM(oracle, TwoSideScore(generator=FilesGenerator(folder), n_samples=1), search, progress=False)
    state2 = read.prepare_reference(ref)
    assert torch.equal(state2.views.images, state.views.images)
    from gen2sm.scores import ReferenceState

    loaded = ReferenceState.load(state2.save(tmp_path / "state2"))  # the viewpoints and the generator survive a save
    assert loaded.viewpoints() == state2.viewpoints() and loaded.generator == state2.generator
    assert state2.viewpoints() == state.viewpoints()
    a, b = made.estimate(state, query), read.estimate(state2, query)
    # the same estimate; the score agrees to rounding only because the oracle reads the views' viewpoints from their
    # meta, which generate_at passes through float32 radians (a real model ignores meta: the states are then equal)
    assert (a.elevation, a.azimuth) == (b.elevation, b.azimuth) and a.score == pytest.approx(b.score, rel=1e-6)
    with pytest.raises(ValueError, match="made by the generator"):  # a state of one generator, an estimator of another
        read.estimate(state, query)
