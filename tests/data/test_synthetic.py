"""Tests of gen2sm.data.synthetic: procedural objects, mesh files and headless renders.

Every convention is pinned with a known answer that a flipped or shifted convention would fail.
"""

from __future__ import annotations

import json
import math
import os

os.environ.setdefault("PYOPENGL_PLATFORM", "egl")

import numpy as np
import pytest

trimesh = pytest.importorskip("trimesh")
pytest.importorskip("pyrender")

from gen2sm.data import synthetic  # noqa: E402
from gen2sm.data.synthetic import (  # noqa: E402
    Render,
    Renderer,
    load_mesh,
    normalise_mesh,
    procedural_object,
    read_render_meta,
    save_mesh,
    save_render,
)
from gen2sm.geometry import viewpoint_to_pose  # noqa: E402

VIEWPOINTS = [(0.0, 0.0), (20.0, 75.0), (45.0, 160.0), (60.0, 250.0), (10.0, 330.0), (35.0, 200.0)]


def _dilate(mask: np.ndarray, k: int = 1) -> np.ndarray:
    h, w = mask.shape
    padded = np.pad(mask, k)
    out = np.zeros_like(mask)
    for dy in range(-k, k + 1):
        for dx in range(-k, k + 1):
            out |= padded[k + dy : k + dy + h, k + dx : k + dx + w]
    return out


def _project(points: np.ndarray, pose: np.ndarray, K: np.ndarray):
    """Pixel coordinates (u, v) and depth z of world points (x_cam = R x + t, OpenCV)."""
    x = points @ pose[:3, :3].T + pose[:3, 3]
    u = K[0, 0] * x[:, 0] / x[:, 2] + K[0, 2]
    v = K[1, 1] * x[:, 1] / x[:, 2] + K[1, 2]
    return u, v, x[:, 2]


def _iou(a: np.ndarray, b: np.ndarray) -> float:
    return float((a & b).sum() / max((a | b).sum(), 1))


def _box(center, size, rgb) -> trimesh.Trimesh:
    box = trimesh.creation.box(extents=[size] * 3)
    box.apply_translation(center)
    box.visual.face_colors = np.array([*rgb, 255], dtype=np.uint8)
    return box


@pytest.fixture(scope="module")
def obj() -> trimesh.Trimesh:
    return procedural_object(3)


@pytest.fixture(scope="module")
def flat(obj):
    with Renderer(obj, size=96, lighting="flat") as renderer:
        yield renderer


@pytest.fixture(scope="module")
def lit(obj):
    with Renderer(obj, size=64, lighting="lit") as renderer:
        yield renderer


# --- projection and conventions -------------------------------------------------------------------


def test_projection_of_vertices_lands_on_the_mask(obj, flat):
    mask_area = []
    for el, az in VIEWPOINTS:
        view = flat.render(el, az, 1.8)
        np.testing.assert_allclose(view.pose, viewpoint_to_pose(el, az, 1.8).numpy(), atol=0, rtol=0)
        u, v, z = _project(np.asarray(obj.vertices), view.pose, view.K)
        assert (z > 0).all()
        cols, rows = np.round(u).astype(int), np.round(v).astype(int)
        assert cols.min() >= 0 and rows.min() >= 0 and cols.max() < 96 and rows.max() < 96
        assert _dilate(view.mask)[rows, cols].all(), (el, az)
        # and conversely the mask is no larger than the projected surface
        splat = np.zeros_like(view.mask)
        splat[rows, cols] = True
        assert (_dilate(splat) & view.mask).sum() >= 0.98 * view.mask.sum(), (el, az)
        # the origin projects onto the principal point, the image centre
        uo, vo, _ = _project(np.zeros((1, 3)), view.pose, view.K)
        assert abs(uo[0] - 48.0) < 1e-9 and abs(vo[0] - 48.0) < 1e-9
        mask_area.append(view.mask.sum())
    assert min(mask_area) > 500  # the object is well inside the image, not a speck


def test_intrinsics_and_pixel_centres():
    sphere = trimesh.creation.icosphere(subdivisions=4, radius=0.4)
    renderer = Renderer(sphere, size=64, fov=49.1, lighting="flat")
    K = renderer.K
    f = 32.0 / math.tan(math.radians(49.1) / 2.0)
    np.testing.assert_allclose(K, [[f, 0, 32.0], [0, f, 32.0], [0, 0, 1]])
    view = renderer.render(15.0, 40.0, 1.8)
    renderer.close()
    rows, cols = np.nonzero(view.mask)
    # a sphere at the origin is centred on (cx, cy) in OpenCV pixel coordinates (centres at integers)
    assert abs(cols.mean() - K[0, 2]) < 0.1 and abs(rows.mean() - K[1, 2]) < 0.1
    # its apparent radius: asin(0.4 / 1.8) off the optical axis
    radius_px = f * math.tan(math.asin(0.4 / 1.8))
    assert abs(math.sqrt(view.mask.sum() / math.pi) - radius_px) < 0.6


@pytest.fixture(scope="module")
def markers():
    mesh = trimesh.util.concatenate(
        [
            _box([0, 0, 0], 0.3, (128, 128, 128)),
            _box([0, 0, 0.4], 0.16, (220, 20, 20)),  # red on +z
            _box([0, 0.4, 0], 0.16, (20, 20, 220)),  # blue on +y
            _box([0.4, 0, 0], 0.16, (20, 200, 20)),  # green on +x
        ]
    )
    with Renderer(mesh, size=64, lighting="flat") as renderer:
        yield renderer


def _blob(image: np.ndarray, channel: int) -> tuple[float, float, int]:
    others = [c for c in range(3) if c != channel]
    sel = (image[..., channel] > 150) & (image[..., others[0]] < 80) & (image[..., others[1]] < 80)
    rows, cols = np.nonzero(sel)
    if len(rows) == 0:
        return math.nan, math.nan, 0
    return float(rows.mean()), float(cols.mean()), int(sel.sum())


def test_sign_conventions(markers):
    c = 32.0
    front = markers.render(0.0, 0.0, 1.8).image  # camera on +x, looking at -x
    red_r, red_c, _ = _blob(front, 0)
    blue_r, blue_c, blue_area_side = _blob(front, 2)
    green_r, green_c, _ = _blob(front, 1)
    assert red_r < c - 8 and abs(red_c - c) < 1.5  # +z is up
    assert blue_c > c + 8 and abs(blue_r - c) < 1.5  # +y is to the right at azimuth 0
    assert abs(green_r - c) < 1.5 and abs(green_c - c) < 1.5  # +x faces the camera

    side = markers.render(0.0, 90.0, 1.8).image  # camera on +y
    blue_r, blue_c, blue_area_near = _blob(side, 2)
    green_r, green_c, _ = _blob(side, 1)
    assert abs(blue_c - c) < 1.5 and abs(blue_r - c) < 1.5
    assert green_c < c - 8  # +x is to the left: the camera moved along its own +x
    back = markers.render(0.0, 270.0, 1.8).image  # camera on -y: blue behind the grey cube
    assert _blob(back, 2)[2] == 0
    # blue, facing the camera at azimuth 90, is nearer and larger than the blue face seen side-on
    assert blue_area_near > blue_area_side

    top = markers.render(90.0, 0.0, 1.8).image  # camera on +z; image down = +x, right = +y
    red_r, red_c, _ = _blob(top, 0)
    green_r, green_c, _ = _blob(top, 1)
    blue_r, blue_c, _ = _blob(top, 2)
    assert abs(red_r - c) < 1.5 and abs(red_c - c) < 1.5
    assert green_r > c + 8 and blue_c > c + 8

    below = markers.render(-45.0, 0.0, 1.8).image  # from below, +z (red) is hidden behind the body
    assert _blob(below, 0)[2] < _blob(markers.render(45.0, 0.0, 1.8).image, 0)[2]


def test_camera_inside_the_object_is_refused(markers):
    with pytest.raises(ValueError, match="inside the object"):
        markers.render(10.0, 30.0, 0.1)  # inside the central cube
    with pytest.raises(ValueError, match="inside the object"):
        markers.render(0.0, 90.0, 0.4)  # inside the blue cube
    # inside the bounding box but outside the surface: a valid (close-up) view
    view = markers.render(0.0, 45.0, 0.3)
    assert view.mask.mean() > 0.5


def test_lights_are_fixed_in_the_world():
    cube = trimesh.creation.box(extents=[0.6, 0.6, 0.6])
    cube.visual.vertex_colors = np.array([180, 180, 180, 255], dtype=np.uint8)
    with Renderer(cube, size=64, lighting="lit") as renderer:
        facing = renderer.render(0.0, 0.0, 1.8).image  # the +x side faces the camera
        oblique = renderer.render(0.0, 50.0, 1.8).image  # the +x side is seen at 50 degrees, on the left
        top = renderer.render(60.0, 0.0, 1.8).image  # the centre pixel is on the top (+z) side
        bottom = renderer.render(-60.0, 0.0, 1.8).image  # ... on the bottom (-z) side
    a = facing[30:34, 30:34].astype(float).mean()
    b = oblique[30:34, 18:22].astype(float).mean()
    # a headlight would make the facing side markedly brighter (cos 0 vs cos 50)
    assert abs(a - b) < 6.0, (a, b)
    assert 40 < a < 240
    # the main light is above the object, shining down
    assert top[30:34, 30:34].astype(float).mean() > bottom[30:34, 30:34].astype(float).mean() + 20


# --- rendering properties -------------------------------------------------------------------------


def test_transparent_texture_is_rendered_opaque():
    from PIL import Image

    quad = trimesh.Trimesh(
        vertices=[[0, -0.4, -0.4], [0, 0.4, -0.4], [0, 0.4, 0.4], [0, -0.4, 0.4]],
        faces=[[0, 1, 2], [0, 2, 3]],
        process=False,
    )
    rgba = np.zeros((8, 8, 4), dtype=np.uint8)
    rgba[..., 0] = 200
    rgba[..., 3] = np.arange(8)[None, :] * 30  # alpha 0 on one side
    quad.visual = trimesh.visual.TextureVisuals(
        uv=[[0, 0], [1, 0], [1, 1], [0, 1]], image=Image.fromarray(rgba, mode="RGBA")
    )
    for lighting in ("flat", "lit"):
        with Renderer(quad, size=32, lighting=lighting) as renderer:
            view = renderer.render(0.0, 0.0, 1.8)
        rows, cols = np.nonzero(view.mask)
        assert cols.max() - cols.min() > 12 and rows.max() - rows.min() > 12, lighting
        assert (view.image[view.mask][:, 0] > view.image[view.mask][:, 1] + 50).mean() > 0.9


def test_determinism(obj, lit):
    a = lit.render(25.0, 40.0, 1.8)
    lit.render(70.0, 300.0, 2.5)
    b = lit.render(25.0, 40.0, 1.8)
    assert np.array_equal(a.image, b.image) and np.array_equal(a.mask, b.mask)
    with Renderer(obj, size=64, lighting="lit") as other:
        c = other.render(25.0, 40.0, 1.8)
    assert np.array_equal(a.image, c.image) and np.array_equal(a.mask, c.mask)
    assert np.array_equal(a.pose, c.pose) and np.array_equal(a.K, c.K)


def test_background_white_object_never_white(flat, lit):
    white = trimesh.creation.box(extents=[0.7, 0.5, 0.4])
    white.visual.vertex_colors = np.array([255, 255, 255, 255], dtype=np.uint8)
    views = [flat.render(30.0, 10.0), lit.render(-20.0, 200.0), lit.render(80.0, 123.0, 3.0)]
    for lighting in ("lit", "flat"):
        with Renderer(white, size=48, lighting=lighting) as renderer:
            views.append(renderer.render(40.0, 30.0))
    for view in views:
        assert view.image.dtype == np.uint8 and view.image.shape == view.mask.shape + (3,)
        assert view.mask.dtype == bool and 0 < view.mask.mean() < 0.9
        assert (view.image[~view.mask] == 255).all()
        assert view.image[view.mask].max() <= 250
        assert np.array_equal(view.mask, (view.image != 255).any(-1))


def test_lit_and_flat_agree_on_the_silhouette(flat, lit, obj):
    with Renderer(obj, size=96, lighting="lit") as renderer:
        a = renderer.render(30.0, 60.0)
    b = flat.render(30.0, 60.0)
    assert np.array_equal(a.mask, b.mask)
    assert not np.array_equal(a.image, b.image)


def test_render_many_and_meta(flat):
    views = flat.render_many([(10.0, 20.0, 1.8), (30.0, -40.0, 2.2), (5.0, 400.0)])
    assert [v.radius for v in views] == [1.8, 2.2, 1.8]
    assert np.array_equal(views[0].image, flat.render(10.0, 20.0, 1.8).image)
    meta = json.loads(json.dumps(views[1].meta))
    assert meta["viewpoint"] == {"elevation": 30.0, "azimuth": -40.0, "radius": 2.2}
    assert meta["object"] == "procedural:3"
    np.testing.assert_allclose(meta["pose"], viewpoint_to_pose(30.0, -40.0, 2.2).numpy())
    np.testing.assert_allclose(meta["K"], flat.K)


# --- procedural objects ---------------------------------------------------------------------------


def test_procedural_is_seeded_and_normalised():
    a, b, c = procedural_object(5), procedural_object(5), procedural_object(6)
    assert np.array_equal(a.vertices, b.vertices) and np.array_equal(a.faces, b.faces)
    assert np.array_equal(a.visual.vertex_colors, b.visual.vertex_colors)
    assert a.vertices.shape != c.vertices.shape or not np.allclose(a.vertices, c.vertices)
    for mesh in (a, c, procedural_object(11, n_parts=3)):
        lo, hi = mesh.bounds
        np.testing.assert_allclose((lo + hi) / 2, 0.0, atol=1e-9)
        assert abs((hi - lo).max() - 1.0) < 1e-9
        assert mesh.visual.kind == "vertex"
        colours = np.asarray(mesh.visual.vertex_colors)[:, :3]
        assert colours.max() <= 250 and len(np.unique(colours, axis=0)) >= 6  # parts x pattern
    assert procedural_object(1).metadata["name"] == "procedural:1"


def _flip_difference(renderer: Renderer, az: float) -> float:
    """Fraction of the silhouettes' union whose colour differs between a view and the mirrored back view."""
    a = renderer.render(0.0, az, 1.8).image.astype(int)
    back = renderer.render(0.0, az + 180.0, 1.8).image.astype(int)
    # mirror about the principal point cx = W / 2 (pixel centres at integers): column j <- W - j
    b = np.full_like(back, 255)
    b[:, 1:] = back[:, :0:-1]
    fg = (a != 255).any(-1) | (b != 255).any(-1)
    return float((np.abs(a - b).max(-1) > 40)[fg].mean())


def test_procedural_is_asymmetric_and_seeds_differ():
    images = []
    for seed in (0, 1, 2):
        with Renderer(procedural_object(seed), size=48, lighting="flat") as renderer:
            assert min(_flip_difference(renderer, az) for az in (0.0, 90.0)) > 0.3, seed
            images.append(renderer.render(20.0, 30.0).image)
    masks = [(image != 255).any(-1) for image in images]
    assert all(_iou(masks[i], masks[j]) < 0.9 for i, j in ((0, 1), (0, 2), (1, 2)))
    # control: the metric does see a mirror-symmetric object as symmetric
    cube = trimesh.creation.box(extents=[0.5, 0.5, 0.5])
    cube.visual.vertex_colors = np.array([90, 140, 200, 255], dtype=np.uint8)
    with Renderer(cube, size=48, lighting="flat") as renderer:
        assert _flip_difference(renderer, 0.0) < 0.02


# --- files ----------------------------------------------------------------------------------------


@pytest.mark.parametrize("suffix", [".obj", ".glb"])
def test_mesh_file_round_trip(tmp_path, obj, flat, suffix):
    path = tmp_path / f"object{suffix}"
    save_mesh(obj, path)
    loaded = load_mesh(path)
    assert isinstance(loaded, trimesh.Trimesh) and loaded.visual.kind == "vertex"
    assert loaded.metadata["name"] == path.name
    np.testing.assert_allclose(loaded.bounds, obj.bounds, atol=1e-6)
    with Renderer(loaded, size=96, lighting="flat") as renderer:
        for el, az in VIEWPOINTS[:3]:
            a, b = flat.render(el, az), renderer.render(el, az)
            assert _iou(a.mask, b.mask) > 0.95
            both = a.mask & b.mask
            assert np.abs(a.image[both].astype(int) - b.image[both].astype(int)).mean() < 10


def test_pybullet_names_are_the_files_of_pybullet_data():
    pybullet_data = pytest.importorskip("pybullet_data")
    from gen2sm.data.meshes import pybullet_path

    path = os.path.join(pybullet_data.getDataPath(), "lego", "lego.obj")
    assert str(pybullet_path("pybullet:lego/lego.obj")) == path
    by_name, by_file = load_mesh("pybullet:lego/lego.obj"), load_mesh(path)
    np.testing.assert_array_equal(by_name.vertices, by_file.vertices)
    assert by_name.metadata["name"] == "lego.obj"
    with pytest.raises(ValueError, match="pybullet_data has no nothing.obj"):
        load_mesh("pybullet:nothing.obj")


def test_load_mesh_y_up_and_normalises(tmp_path):
    # a tall thin box along +y in a y-up file becomes tall along +z, and is normalised
    box = trimesh.creation.box(extents=[0.2, 3.0, 0.4])
    box.apply_translation([5.0, 1.0, -2.0])
    path = tmp_path / "tall.glb"
    save_mesh(box, path)
    mesh = load_mesh(path, up="y")
    lo, hi = mesh.bounds
    np.testing.assert_allclose(hi - lo, [0.2 / 3, 0.4 / 3, 1.0], atol=1e-6)
    np.testing.assert_allclose(lo + hi, 0.0, atol=1e-6)
    assert load_mesh(path).extents.argmax() == 1
    scene = normalise_mesh(trimesh.Scene([box]))
    np.testing.assert_allclose(scene.bounds, [[-1 / 30, -0.5, -0.4 / 6], [1 / 30, 0.5, 0.4 / 6]], atol=1e-9)


def test_duck_is_textured_and_upright():
    pytest.importorskip("pybullet_data")
    duck = load_mesh("duck")
    assert isinstance(duck, trimesh.Trimesh) and duck.visual.kind == "texture"
    assert duck.metadata["name"] == "duck"
    np.testing.assert_allclose(duck.bounds.sum(0), 0.0, atol=1e-9)
    assert abs(duck.extents.max() - 1.0) < 1e-9
    v = np.asarray(duck.vertices)
    z = v[:, 2]
    bottom, top = v[z < z.min() + 0.1], v[z > z.max() - 0.1]
    # standing on its broad flat base (low z), the narrow head on top
    assert np.ptp(bottom[:, 0]) * np.ptp(bottom[:, 1]) > 2.0 * np.ptp(top[:, 0]) * np.ptp(top[:, 1])
    with Renderer("duck", size=64, lighting="flat") as renderer:
        view = renderer.render(10.0, 90.0)
        assert view.object_name == "duck"
    colours = view.image[view.mask]
    assert len(np.unique(colours, axis=0)) > 50
    rows = np.nonzero(view.mask.any(1))[0]
    assert rows.max() - rows.min() > 20


def test_save_render_round_trip(tmp_path, flat):
    from PIL import Image

    view = flat.render(20.0, 135.0, 2.0)
    path = tmp_path / "view.png"
    save_render(view, path)
    assert read_render_meta(path) == json.loads(json.dumps(view.meta))
    pixels = np.asarray(Image.open(path).convert("RGB"))
    assert np.array_equal(pixels, view.image)
    assert np.array_equal((pixels != 255).any(-1), view.mask)
    plain = tmp_path / "plain.png"
    Image.fromarray(view.image).save(plain)
    assert read_render_meta(plain) is None


# --- bad input ------------------------------------------------------------------------------------


def test_bad_input_raises_value_error(flat, tmp_path):
    with pytest.raises(ValueError, match="elevation"):
        flat.render(95.0, 0.0)
    with pytest.raises(ValueError, match="azimuth"):
        flat.render(10.0, float("nan"))
    with pytest.raises(ValueError, match="radius"):
        flat.render(10.0, 0.0, 0.0)
    with pytest.raises(ValueError, match="radius"):
        flat.render(10.0, 0.0, float("inf"))
    with pytest.raises(ValueError, match="duck"):
        load_mesh("no-such-mesh")
    with pytest.raises(ValueError, match="duck"):
        Renderer("no-such-mesh.obj")
    with pytest.raises(ValueError, match="procedural"):
        load_mesh("procedural:abc")
    bad = tmp_path / "bad.obj"
    bad.write_bytes(b"\x00\x01 not a mesh")
    with pytest.raises(ValueError):
        load_mesh(bad)
    with pytest.raises(ValueError, match="up"):
        load_mesh("duck", up="x")
    with pytest.raises(ValueError, match="lighting"):
        Renderer(procedural_object(0), lighting="shiny")
    with pytest.raises(ValueError, match="fov"):
        Renderer(procedural_object(0), fov=180.0)
    with pytest.raises(ValueError, match="seed"):
        procedural_object(-1)
    with pytest.raises(ValueError, match=r"\.png"):
        save_render(flat.render(0.0, 0.0), tmp_path / "view.jpg")
    with pytest.raises(ValueError, match="obj"):
        save_mesh(procedural_object(0), tmp_path / "mesh.stl")


def test_closed_renderer_raises(obj):
    renderer = Renderer(obj, size=32, lighting="flat")
    renderer.close()
    renderer.close()
    with pytest.raises(RuntimeError):
        renderer.render(0.0, 0.0)


def test_public_names():
    for name in synthetic.__all__:
        assert getattr(synthetic, name).__doc__ or name in ("MESH_NAMES",)
    assert isinstance(Render.meta, property)


def test_closing_a_renderer_mid_draw_leaves_the_drawing_renderer_its_context(obj, monkeypatch):
    """``close`` (also run by ``__del__``, i.e. by the garbage collector at any allocation) restores
    the context that was current, so another renderer's draw in progress goes on. Known answer: the
    interrupted draw equals the same draw by a fresh renderer, pixel for pixel."""
    egl = pytest.importorskip("OpenGL.EGL")
    from OpenGL.GL import shaders

    expected = Renderer(obj, size=32, lighting="lit")
    want = expected.render(20.0, 75.0)
    expected.close()

    drawing = Renderer(obj, size=32, lighting="lit")
    victim = Renderer(obj, size=32, lighting="lit")
    victim.render(0.0, 0.0)
    platform = getattr(drawing._renderer, "_platform", None)
    if type(platform).__name__ != "EGLPlatform":
        pytest.skip("the context bookkeeping under test is EGL's")
    link = shaders.glLinkProgram
    closed = []

    def link_after_a_collection(program):
        if not closed:  # the collector frees another renderer while this one links its first program
            victim.close()
            closed.append(synthetic._handle(egl.eglGetCurrentContext()))
        return link(program)

    monkeypatch.setattr(shaders, "glLinkProgram", link_after_a_collection)
    context = synthetic._handle(platform._egl_context)
    got = drawing.render(20.0, 75.0)
    monkeypatch.undo()
    drawing.close()
    assert closed == [context]  # the drawing renderer's context was current again after the close
    np.testing.assert_array_equal(got.image, want.image)
    np.testing.assert_array_equal(got.mask, want.mask)
    assert victim._renderer is None
