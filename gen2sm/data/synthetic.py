r"""Synthetic objects and headless renders in gen2sm's conventions.

This module makes test objects and renders them at a viewpoint ``(elevation, azimuth, radius)``:
seeded procedural, clearly asymmetric, textured objects (:func:`procedural_object`), mesh files
(OBJ with its ``.mtl``/texture, GLB/GLTF, PLY; :func:`load_mesh`) and a headless renderer
(:class:`Renderer`, pyrender over EGL) that returns the RGB image on a white background, the mask,
the intrinsics ``K`` and the pose. Tests, benchmarks and an "oracle" backbone (one that renders the
object at any requested viewpoint) build on it.

Conventions
-----------
All conventions are those of :mod:`gen2sm.geometry`, and this module converts through it:

* **Object frame.** z is up, the object sits at the origin. Loaded meshes are normalised
  (:func:`normalise_mesh`): bounding-box centre at the origin, largest bounding-box side 1, so the
  object lies inside :math:`[-0.5, 0.5]^3` (the Zero123/Objaverse convention).
* **Viewpoint.** Elevation :math:`\theta` (degrees above the xy-plane), azimuth :math:`\phi`
  (degrees, ``atan2(y, x)`` of the camera centre), radius :math:`r` (object units): the camera
  centre is :func:`gen2sm.geometry.camera_center`, it looks at the origin and has no roll (image up
  is the projection of +z).
* **Pose** (:attr:`Render.pose`) is the OpenCV world-to-camera matrix of
  :func:`gen2sm.geometry.viewpoint_to_pose`: :math:`x_{cam} = R x + t`, camera x right, y down,
  z forward.
* **Intrinsics.** Square images of ``size`` pixels, ``fx = fy = (size / 2) / tan(fov / 2)``,
  principal point ``(cx, cy) = (W / 2, H / 2)``. Pixel coordinates follow OpenCV: the centre of the
  pixel in row ``i`` and column ``j`` is at ``(u, v) = (j, i)``, so a point lands in pixel
  ``(round(v), round(u))`` with ``u = fx x / z + cx``, ``v = fy y / z + cy`` (camera coordinates).
  The renders are made to match this exactly.

Rendering is deterministic (the same viewpoint gives identical pixels, also across renderer
instances and processes on one OpenGL implementation; another driver may differ slightly), reuses
one scene and one offscreen context per :class:`Renderer` (only the camera moves), and the lights
are fixed in the *world* frame, so appearance changes with the viewpoint only through geometry.
Object pixels are never pure white (every channel is clamped to at most 250) and
background pixels are exactly ``(255, 255, 255)``: the mask is recoverable from a saved RGB image as
"pixel not white". The mask is the multisample coverage of each pixel (on where the object covers
about half of it or more), so it agrees with the anti-aliased colours and with ``K``.

pyrender and trimesh (the ``render`` extra, ``pip install "gen2sm[render]"``) are imported when
first needed, inside :class:`Renderer` and the mesh functions, so importing this module is cheap and
works without them (:class:`Render`, :func:`save_render` and :func:`read_render_meta` need neither);
``PYOPENGL_PLATFORM`` defaults to ``egl`` (headless).

The objects themselves (procedural meshes, mesh files, the object frame) are
:mod:`gen2sm.data.meshes`; their public names are re-exported here.

Example:
    >>> obj = procedural_object(0)
    >>> with Renderer(obj, size=64) as renderer:  # doctest: +SKIP
    ...     view = renderer.render(elevation=30.0, azimuth=45.0, radius=1.8)
    >>> view.image.shape, view.mask.dtype, view.pose.shape  # doctest: +SKIP
    ((64, 64, 3), dtype('bool'), (4, 4))
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

os.environ.setdefault("PYOPENGL_PLATFORM", "egl")

import numpy as np  # noqa: E402

from gen2sm._checks import check_elevation, check_positive_int  # noqa: E402
from gen2sm._optional import optional_import  # noqa: E402
from gen2sm.data.meshes import MESH_NAMES, MeshLike, load_mesh, normalise_mesh, procedural_object, save_mesh  # noqa: E402
from gen2sm.geometry import camera_center, rotation_z, viewpoint_to_pose  # noqa: E402
from gen2sm.images import META_KEY, read_render_meta  # noqa: E402  (the PNG metadata's one reader)
from gen2sm.pixels import WHITE_THRESHOLD, ZERO123_FOV, to_float  # noqa: E402

if TYPE_CHECKING:
    import trimesh

__all__ = [
    "MESH_NAMES",
    "Render",
    "Renderer",
    "load_mesh",
    "normalise_mesh",
    "procedural_object",
    "read_render_meta",
    "save_mesh",
    "save_render",
]


#: Largest value of any channel of an object pixel, so that object pixels are never pure white: the
#: white rule (:data:`gen2sm.pixels.WHITE_THRESHOLD`, every channel above it) recovers the mask exactly.
MAX_OBJECT_VALUE = WHITE_THRESHOLD


# World-fixed lighting of the "lit" mode: ambient intensity (linear) and directional lights given as
# (direction from the object towards the light, intensity). Light from above, a fill from the other
# side and a dim one from below, so that no side of the object is left flat.
_AMBIENT = 0.3
_LIGHTS = (
    ((0.45, 0.3, 0.85), 2.2),
    ((-0.7, -0.5, 0.35), 1.0),
    ((0.2, -0.6, -0.75), 0.6),
)
_ZNEAR = 0.01
_ZFAR = 100.0
# A pixel is on the object when its multisample coverage (alpha, 0..255) reaches this: 2 of the
# 4 samples of pyrender's framebuffer.
_COVERAGE = 96


# --------------------------------------------------------------------------------------------------
# Render record
# --------------------------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class Render:
    """One rendered view of an object.

    Attributes:
        image: ``(H, W, 3)`` uint8 RGB; background exactly ``(255, 255, 255)``, object pixels have
            every channel ``<= 250``.
        mask: ``(H, W)`` bool, True where the object covers at least about half of the pixel
            (multisample coverage); equals ``(image != 255).any(-1)``.
        K: ``(3, 3)`` float64 intrinsics in pixels, principal point ``(W / 2, H / 2)`` (OpenCV pixel
            coordinates: pixel centres at integers).
        pose: ``(4, 4)`` float64 OpenCV world-to-camera pose
            (:func:`gen2sm.geometry.viewpoint_to_pose`).
        elevation: degrees above the object's xy-plane.
        azimuth: degrees, ``atan2(y, x)`` of the camera centre, as requested (not wrapped).
        radius: distance of the camera centre from the origin, object units.
        object_name: name of the rendered object (e.g. ``"duck"``, ``"procedural:3"``).
        depth: ``(H, W)`` float32 camera-frame depth ``z`` (object units) of the nearest surface, 0
            off the object (``~mask``); the depth buffer takes one sample per pixel, so along the
            silhouette it may miss the object where the coverage mask has it (it is 0 there) or
            the reverse (it is set to 0 off the mask). ``None`` for renders read back from files.
        roll: the camera's turn about its optical axis, degrees (``Renderer.render(roll=...)``).
    """

    image: np.ndarray
    mask: np.ndarray
    K: np.ndarray
    pose: np.ndarray
    elevation: float
    azimuth: float
    radius: float
    object_name: str
    depth: np.ndarray | None = None
    roll: float = 0.0

    @property
    def meta(self) -> dict[str, Any]:
        """JSON-serialisable metadata of the view.

        Returns:
            ``{"viewpoint": {"elevation", "azimuth", "radius"}, "K": 3x3 nested list,
            "pose": 4x4 nested list, "object": name}``; angles in degrees.
        """
        viewpoint = {"elevation": float(self.elevation), "azimuth": float(self.azimuth), "radius": float(self.radius)}
        if self.roll:
            viewpoint["roll"] = float(self.roll)
        return {
            "viewpoint": viewpoint,
            "K": np.asarray(self.K, dtype=np.float64).tolist(),
            "pose": np.asarray(self.pose, dtype=np.float64).tolist(),
            "object": str(self.object_name),
        }


# --------------------------------------------------------------------------------------------------
# Renderer
# --------------------------------------------------------------------------------------------------


def _import_pyrender():
    os.environ.setdefault("PYOPENGL_PLATFORM", "egl")
    return optional_import("pyrender", "gen2sm.data.synthetic.Renderer",
                           hint="it also needs an OpenGL platform (headless: PYOPENGL_PLATFORM=egl with EGL/Mesa)")


def _import_trimesh():
    return optional_import("trimesh", "gen2sm.data.synthetic.Renderer")


def _handle(x: Any) -> int:
    """The address of an EGL handle (display, surface or context); 0 for a null one."""
    import ctypes

    if x is None:
        return 0
    if isinstance(x, int):
        return x
    return ctypes.cast(x, ctypes.c_void_p).value or 0


def _current_egl() -> tuple[Any, Any, Any, Any] | None:
    """``(display, draw, read, context)`` of the calling thread's current EGL context, or None.

    None when no context is current (or EGL cannot say), so there is nothing to restore.
    """
    try:
        from OpenGL import EGL

        context = EGL.eglGetCurrentContext()
        if not _handle(context):
            return None
        return (
            EGL.eglGetCurrentDisplay(),
            EGL.eglGetCurrentSurface(EGL.EGL_DRAW),
            EGL.eglGetCurrentSurface(EGL.EGL_READ),
            context,
        )
    except Exception:  # no EGL library: nothing was current through it
        return None


def _srgb_to_linear(c: np.ndarray) -> np.ndarray:
    return np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4)


def _light_pose(direction: tuple[float, float, float]) -> np.ndarray:
    """World pose of a directional light shining from ``direction`` towards the origin (along -z)."""
    z = np.asarray(direction, dtype=np.float64)
    z /= np.linalg.norm(z)
    helper = np.array([0.0, 0.0, 1.0]) if abs(z[2]) < 0.9 else np.array([1.0, 0.0, 0.0])
    x = np.cross(helper, z)
    x /= np.linalg.norm(x)
    pose = np.eye(4)
    pose[:3, 0], pose[:3, 1], pose[:3, 2] = x, np.cross(z, x), z
    return pose


def _winding_number(point: np.ndarray, triangles: np.ndarray) -> float:
    """Generalised winding number of ``point`` w.r.t. outward-oriented triangles ``(F, 3, 3)``.

    About 1 inside a closed surface (n inside n overlapping ones), 0 outside, and robust to small
    holes (Jacobson et al. 2013); the solid angles use the Van Oosterom-Strackee formula.
    """
    d = triangles - point
    a, b, c = d[:, 0], d[:, 1], d[:, 2]
    la, lb, lc = (np.linalg.norm(x, axis=1) for x in (a, b, c))
    det = np.einsum("ij,ij->i", a, np.cross(b, c))
    div = la * lb * lc + np.einsum("ij,ij->i", a, b) * lc + np.einsum("ij,ij->i", a, c) * lb
    div = div + np.einsum("ij,ij->i", b, c) * la
    return float(2.0 * np.arctan2(det, div).sum() / (4.0 * np.pi))


def _as_viewpoint_number(x: Any, name: str) -> float:
    arr = np.asarray(x.detach().cpu() if hasattr(x, "detach") else x)
    if arr.size != 1 or arr.dtype.kind not in "iuf":
        raise ValueError(f"{name} must be a single real number, got {x!r}")
    value = float(arr.reshape(()))
    if not math.isfinite(value):
        raise ValueError(f"{name} must be finite, got {value}")
    return value


class Renderer:
    """Headless renderer of one object at viewpoints ``(elevation, azimuth, radius)``.

    One pyrender scene and one offscreen GL context are made at construction; each render only moves
    the camera, so renders are fast and deterministic. The object is rendered as given (no
    normalisation; :func:`load_mesh` and :func:`procedural_object` already normalise). Materials are
    rendered non-metallic and rough, so shading is close to diffuse. Back faces are drawn (meshes
    with inconsistent winding show no holes).

    Args:
        mesh: a :class:`trimesh.Trimesh`, a :class:`trimesh.Scene` or a name/path for
            :func:`load_mesh`.
        size: image width = height in pixels.
        fov: vertical = horizontal field of view in degrees, in (0, 180); the default 49.1° is the
            Zero123 camera (35 mm lens on a 32 mm sensor).
        lighting: ``"lit"``: ambient light plus three directional lights fixed in the world frame
            (from above, a fill from the side, a dim one from below); ``"flat"``: unlit, the pixels
            are the surface colours (pyrender's FLAT mode).
        name: object name stored in each :class:`Render`; default ``mesh.metadata["name"]``, the
            name/file name given, or ``"mesh"``.

    Raises:
        ValueError: on a bad ``size``, ``fov``, ``lighting`` or mesh.
        gen2sm._optional.MissingExtraError: an ImportError (and ValueError) naming the ``render``
            extra when pyrender or trimesh is not installed.

    Example:
        >>> with Renderer("procedural:0", size=64, lighting="flat") as r:  # doctest: +SKIP
        ...     views = r.render_many([(0.0, az, 1.8) for az in (0.0, 90.0, 180.0)])
    """

    def __init__(
        self,
        mesh: MeshLike | str | os.PathLike,
        size: int = 128,
        fov: float = ZERO123_FOV,
        lighting: str = "lit",
        *,
        name: str | None = None,
    ) -> None:
        self._renderer = None
        self._size = check_positive_int(size, "size")
        fov = _as_viewpoint_number(fov, "fov")
        if not 0.0 < fov < 180.0:
            raise ValueError(f"fov must be in (0, 180) degrees, got {fov:g}")
        if lighting not in ("lit", "flat"):
            raise ValueError(f"lighting must be 'lit' or 'flat', got {lighting!r}")
        trimesh = _import_trimesh()
        if isinstance(mesh, (str, os.PathLike)):
            mesh = load_mesh(mesh)
        elif not isinstance(mesh, (trimesh.Trimesh, trimesh.Scene)):
            raise ValueError(
                "mesh must be a trimesh.Trimesh, trimesh.Scene, mesh name or file path, "
                f"got {type(mesh).__name__}"
            )
        geometries = self._geometries(mesh)
        if not geometries:
            raise ValueError("mesh holds no triangles to render")
        self._fov = fov
        self._lighting = lighting
        self._name = str(name if name is not None else (mesh.metadata.get("name") or "mesh"))
        self._bounds = np.asarray(mesh.bounds, dtype=np.float64)
        self._triangles = np.concatenate(
            [
                trimesh.transform_points(np.asarray(g.vertices, dtype=np.float64), T)[np.asarray(g.faces)]
                for g, T in geometries
            ]
        )
        self._points = np.unique(self._triangles.reshape(-1, 3), axis=0)
        self._extent = float(np.max(np.abs(self._bounds)))

        f = 0.5 * self._size / math.tan(math.radians(fov) / 2.0)
        c = 0.5 * self._size
        self._K = np.array([[f, 0.0, c], [0.0, f, c], [0.0, 0.0, 1.0]])

        pyrender = _import_pyrender()
        self._pyrender = pyrender
        self._scene = pyrender.Scene(bg_color=[1.0, 1.0, 1.0, 0.0], ambient_light=[_AMBIENT] * 3)
        for geometry, transform in geometries:
            self._scene.add(self._pyrender_mesh(geometry), pose=transform)
        if lighting == "lit":
            for direction, intensity in _LIGHTS:
                light = pyrender.DirectionalLight(color=np.ones(3), intensity=intensity)
                self._scene.add(light, pose=_light_pose(direction))
        # pyrender's pixel (i, j) covers [j, j + 1) x [i, i + 1) with its principal point; OpenCV puts
        # pixel centres at integers, hence the half-pixel shift that makes the render match K.
        self._zfar = _ZFAR
        self._camera = pyrender.IntrinsicsCamera(f, f, c + 0.5, c + 0.5, znear=_ZNEAR, zfar=self._zfar)
        self._camera_node = self._scene.add(self._camera, pose=np.eye(4))
        self._flags = pyrender.RenderFlags.SKIP_CULL_FACES | pyrender.RenderFlags.RGBA
        if lighting == "flat":
            self._flags |= pyrender.RenderFlags.FLAT
        self._renderer = pyrender.OffscreenRenderer(self._size, self._size)

    # -- construction helpers ----------------------------------------------------------------------

    @staticmethod
    def _geometries(mesh: MeshLike) -> list[tuple[trimesh.Trimesh, np.ndarray]]:
        trimesh = _import_trimesh()
        if isinstance(mesh, trimesh.Trimesh):
            return [(mesh, np.eye(4))] if len(mesh.faces) else []
        out = []
        for node in mesh.graph.nodes_geometry:
            transform, geometry_name = mesh.graph[node]
            geometry = mesh.geometry.get(geometry_name)
            if isinstance(geometry, trimesh.Trimesh) and len(geometry.faces):
                out.append((geometry, np.asarray(transform, dtype=np.float64)))
        return out

    def _pyrender_mesh(self, geometry: trimesh.Trimesh):
        pyrender = self._pyrender
        kind = geometry.visual.kind if geometry.visual.defined else None
        if kind == "texture":
            mesh = pyrender.Mesh.from_trimesh(geometry, smooth=True)
            for primitive in mesh.primitives:
                material = primitive.material
                material.alphaMode = "OPAQUE"
                material.metallicFactor = 0.0
                material.roughnessFactor = 1.0
                # Opaque: the alpha channel of the output is the coverage that the mask is made of.
                factor = np.array(material.baseColorFactor, dtype=np.float64)
                factor[3] = 1.0
                material.baseColorFactor = factor
                texture = material.baseColorTexture
                source = None if texture is None else getattr(texture, "source", None)
                if isinstance(source, np.ndarray) and source.ndim == 3 and source.shape[2] == 4:
                    source = np.array(source)
                    source[..., 3] = 255 if source.dtype == np.uint8 else 1.0
                    material.baseColorTexture = source
            return mesh
        material = pyrender.MetallicRoughnessMaterial(
            alphaMode="OPAQUE", baseColorFactor=[1.0, 1.0, 1.0, 1.0], metallicFactor=0.0, roughnessFactor=1.0
        )
        if kind == "face":
            smooth = False
            colors = to_float(np.repeat(np.asarray(geometry.visual.face_colors), 3, axis=0), np.float64)
        elif kind == "vertex":
            smooth = True
            colors = to_float(geometry.visual.vertex_colors, np.float64)
        else:
            smooth = True
            colors = np.tile([0.6, 0.6, 0.6, 1.0], (len(geometry.vertices), 1))
        colors = colors.copy()
        colors[:, 3] = 1.0
        if self._lighting == "lit":
            # The lit shader multiplies vertex colours in linear space before its gamma 1/2.2; decode
            # them from sRGB first, as the shader does for textures, so colours look as in flat mode.
            colors[:, :3] = _srgb_to_linear(colors[:, :3])
        if smooth:
            positions = np.asarray(geometry.vertices, dtype=np.float32)
            normals = np.asarray(geometry.vertex_normals, dtype=np.float32)
            indices = np.asarray(geometry.faces, dtype=np.uint32)
        else:
            positions = np.asarray(geometry.vertices[geometry.faces].reshape(-1, 3), dtype=np.float32)
            normals = np.repeat(np.asarray(geometry.face_normals, dtype=np.float32), 3, axis=0)
            indices = None
        primitive = pyrender.Primitive(
            positions=positions,
            normals=normals,
            color_0=colors.astype(np.float32),
            indices=indices,
            material=material,
            mode=pyrender.constants.GLTF.TRIANGLES,
        )
        return pyrender.Mesh(primitives=[primitive])

    # -- public API --------------------------------------------------------------------------------

    @property
    def K(self) -> np.ndarray:
        """``(3, 3)`` float64 intrinsics in pixels.

        ``fx = fy = (size / 2) / tan(fov / 2)``, ``cx = cy = size / 2``; a copy.
        """
        return self._K.copy()

    @property
    def size(self) -> int:
        """Image width = height in pixels."""
        return self._size

    @property
    def fov(self) -> float:
        """Field of view in degrees (vertical = horizontal)."""
        return self._fov

    @property
    def lighting(self) -> str:
        """``"lit"`` or ``"flat"``."""
        return self._lighting

    @property
    def object_name(self) -> str:
        """Name stored in each :class:`Render`."""
        return self._name

    def _check_viewpoint(self, elevation: Any, azimuth: Any, radius: Any) -> tuple[float, float, float]:
        el = _as_viewpoint_number(elevation, "elevation")
        check_elevation(el)
        az = _as_viewpoint_number(azimuth, "azimuth")
        r = _as_viewpoint_number(radius, "radius")
        if r <= 0.0:
            raise ValueError(f"radius must be positive (distance of the camera from the origin), got {r:g}")
        center = camera_center(el, az, r).numpy()
        lo, hi = self._bounds[0] - _ZNEAR, self._bounds[1] + _ZNEAR
        if np.all(center > lo) and np.all(center < hi) and _winding_number(center, self._triangles) > 0.5:
            raise ValueError(
                f"radius {r:g} puts the camera inside the object (it reaches {self._extent:.3g} from "
                f"the origin along an axis); use a larger radius"
            )
        return el, az, r

    def render(self, elevation: float, azimuth: float, radius: float = 1.8, roll: float = 0.0) -> Render:
        """Render the object from one viewpoint.

        Args:
            elevation: degrees above the object's xy-plane, in [-90, 90].
            azimuth: degrees, ``atan2(y, x)`` of the camera centre (any finite value).
            radius: distance of the camera centre from the origin in object units (> 0, the camera
                outside the object; a camera inside the bounding box but outside the surface is fine,
                parts nearer than 0.01 are clipped).
            roll: the camera turned about its optical axis by this many degrees: its rotation is
                ``R_z(roll) @ R`` (camera x right, y down, so the object turns by ``roll``
                clockwise on the screen: ``load_view(render, roll=-roll)`` undoes it).

        Returns:
            A :class:`Render` with ``pose = viewpoint_to_pose(elevation, azimuth, radius)`` (its
            rotation turned by ``roll``).

        Raises:
            ValueError: on a non-finite number, an elevation outside [-90, 90], a radius ``<= 0`` or
                one that puts the camera inside the object (generalised winding number > 1/2).
            RuntimeError: if the renderer was closed.
        """
        if self._renderer is None:
            raise RuntimeError("this Renderer is closed; make a new one")
        el, az, r = self._check_viewpoint(elevation, azimuth, radius)
        roll = _as_viewpoint_number(roll, "roll")
        pose = viewpoint_to_pose(el, az, r).numpy().astype(np.float64)
        if roll:
            pose[:3, :3] = rotation_z(roll).numpy() @ pose[:3, :3]
        R, t = pose[:3, :3], pose[:3, 3]
        c2w_cv = np.eye(4)
        c2w_cv[:3, :3] = R.T
        c2w_cv[:3, 3] = -R.T @ t
        c2w_gl = c2w_cv @ np.diag([1.0, -1.0, -1.0, 1.0])
        zfar = max(_ZFAR, 2.0 * (r + self._extent))
        if zfar != self._zfar:
            self._camera.zfar = self._zfar = zfar
        self._scene.set_pose(self._camera_node, c2w_gl)
        rgba, depth = self._renderer.render(self._scene, flags=self._flags)
        # The mask is the multisample coverage (alpha over a transparent background), not the depth
        # buffer: pyrender resolves depth by taking one sample, which sits off the pixel centre and
        # would shift the mask by up to half a pixel against the colours and K.
        mask = np.asarray(rgba[..., 3]) >= _COVERAGE
        image = np.array(rgba[..., :3], dtype=np.uint8)
        image[~mask] = 255
        image[mask] = np.minimum(image[mask], MAX_OBJECT_VALUE)
        depth = np.where(mask, np.asarray(depth, dtype=np.float32), np.float32(0.0))
        return Render(
            image=image,
            mask=mask,
            K=self.K,
            pose=pose,
            elevation=el,
            azimuth=az,
            radius=r,
            object_name=self._name,
            depth=depth,
            roll=roll,
        )

    def silhouette_bbox(self, elevation: float, azimuth: float, radius: float = 1.8) -> tuple[int, int, int, int]:
        """Predicted tight mask box ``(x1, y1, x2, y2)`` of a render, from projected vertices; no GL.

        The projection of every vertex with the render's pose and K, rounded to the pixels whose
        centres the silhouette covers (``ceil`` of the minimum, ``floor`` of the maximum). It agrees
        with the rendered mask's box to about a pixel (thin parts and anti-aliasing differ), at a
        fraction of a render's cost.
        """
        el, az, r = self._check_viewpoint(elevation, azimuth, radius)
        pose = viewpoint_to_pose(el, az, r).numpy()
        cam = self._points @ pose[:3, :3].T + pose[:3, 3]
        z = np.maximum(cam[:, 2], 1e-9)
        u = self._K[0, 0] * cam[:, 0] / z + self._K[0, 2]
        v = self._K[1, 1] * cam[:, 1] / z + self._K[1, 2]
        n = self._size - 1
        clip = lambda x: int(min(max(x, 0), n))  # noqa: E731
        return (clip(math.ceil(u.min())), clip(math.ceil(v.min())), clip(math.floor(u.max())), clip(math.floor(v.max())))

    def render_many(self, viewpoints: Iterable[tuple[float, float, float]]) -> list[Render]:
        """Render several viewpoints.

        Args:
            viewpoints: iterable of ``(elevation, azimuth, radius)`` (degrees, degrees, object units);
                ``(elevation, azimuth)`` pairs use the default radius 1.8.

        Returns:
            One :class:`Render` per viewpoint, in order.
        """
        out = []
        for i, vp in enumerate(viewpoints):
            vp = tuple(vp)
            if len(vp) not in (2, 3):
                raise ValueError(f"viewpoint {i} must be (elevation, azimuth[, radius]), got {vp!r}")
            out.append(self.render(*vp))
        return out

    def close(self) -> None:
        """Release the GL context and buffers; later renders raise. Safe to call twice.

        Other renderers stay usable: with EGL, pyrender's own ``OffscreenRenderer.delete`` would
        terminate the EGL display that all contexts on the device share, so only this renderer's
        context is destroyed here, and whichever context was current before the call is current
        again after it. That matters because ``close`` also runs from ``__del__``, which the garbage
        collector may call in the middle of another renderer's draw (while pyrender links a shader
        program, say); leaving no context current there would fail that draw.
        """
        renderer, self._renderer = getattr(self, "_renderer", None), None
        if renderer is None:
            return
        platform = getattr(renderer, "_platform", None)
        if type(platform).__name__ != "EGLPlatform":
            renderer.delete()
            return
        from OpenGL import EGL

        previous = _current_egl()
        try:
            platform.make_current()
            renderer._renderer.delete()
        finally:
            display, context = platform._egl_display, platform._egl_context
            if display is not None and context is not None:
                EGL.eglMakeCurrent(display, EGL.EGL_NO_SURFACE, EGL.EGL_NO_SURFACE, EGL.EGL_NO_CONTEXT)
                EGL.eglDestroyContext(display, context)
                if previous is not None and _handle(previous[3]) != _handle(context):
                    EGL.eglMakeCurrent(*previous)
            platform._egl_context = None
            platform._egl_display = None  # never eglTerminate the shared display
            # pyrender's __del__ would call delete() again; leave it nothing to do
            renderer._renderer = None
            renderer._platform = None

    def __enter__(self) -> Renderer:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()

    def __del__(self) -> None:
        try:
            self.close()
        except Exception:  # interpreter shutdown or a lost context: nothing left to free
            pass

    def __repr__(self) -> str:
        state = "closed" if self._renderer is None else "open"
        return (
            f"Renderer({self._name!r}, size={self._size}, fov={self._fov:g}, "
            f"lighting={self._lighting!r}, {state})"
        )


# --------------------------------------------------------------------------------------------------
# Saving renders
# --------------------------------------------------------------------------------------------------


def save_render(render: Render, path: str | os.PathLike) -> None:
    """Save a render's RGB image as a lossless PNG with its metadata in a text chunk.

    The chunk is named ``"gen2sm"`` and holds ``json.dumps(render.meta)``. Only RGB is written
    (white background); the mask is recoverable as "pixel not pure white", since object pixels are
    never pure white.

    Args:
        render: the :class:`Render` to save.
        path: destination ending in ``.png``; its folder must exist.

    Raises:
        ValueError: if ``path`` does not end in ``.png``, its folder is missing or ``render`` is not a Render.
    """
    from PIL import Image, PngImagePlugin

    if not isinstance(render, Render):
        raise ValueError(f"render must be a Render, got {type(render).__name__}")
    path = Path(path)
    if path.suffix.lower() != ".png":
        raise ValueError(f"save_render writes PNG files; the path must end in .png, got {path.name!r}")
    if not path.parent.is_dir():
        raise ValueError(f"the folder of {path.name!r} does not exist")
    info = PngImagePlugin.PngInfo()
    info.add_text(META_KEY, json.dumps(render.meta))
    image = Image.fromarray(np.ascontiguousarray(render.image, dtype=np.uint8), mode="RGB")
    image.save(path, format="PNG", pnginfo=info)
