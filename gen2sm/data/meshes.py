"""The objects gen2sm renders: seeded procedural meshes and mesh files, in gen2sm's object frame.

* :func:`procedural_object` — a seeded, clearly asymmetric, textured object (boxes, cylinders,
  cones and ellipsoids with coloured patterns);
* :func:`load_mesh` — a mesh file (OBJ with its ``.mtl``/texture, GLB/GLTF, PLY), the pybullet duck
  (``"duck"``) or a procedural object by name (``"procedural:<seed>"``); :func:`save_mesh`;
* :func:`normalise_mesh` — the object frame: bounding-box centre at the origin, largest side 1, z up.

Rendering them is :mod:`gen2sm.data.synthetic` (whose docstring states every convention), which
re-exports these names. The meshes are trimesh's, part of the ``render`` extra
(``pip install "gen2sm[render]"``); trimesh is imported when a function here first needs it.
"""

from __future__ import annotations

import colorsys
import math
import os
from pathlib import Path
from typing import TYPE_CHECKING, Any, Union

import numpy as np

from gen2sm._checks import check_positive_int
from gen2sm._optional import optional_import
from gen2sm.pixels import to_uint8

if TYPE_CHECKING:
    import trimesh

__all__ = ["MESH_NAMES", "MeshLike", "load_mesh", "normalise_mesh", "procedural_object", "pybullet_path", "save_mesh"]

MeshLike = Union["trimesh.Trimesh", "trimesh.Scene"]

#: Mesh names that :func:`load_mesh` knows besides file paths (``"procedural:<seed>"`` for any seed,
#: ``"pybullet:<path>"`` for any mesh file of ``pybullet_data``).
MESH_NAMES = ("duck", "procedural:<seed>", "pybullet:<path>")


def _trimesh():
    """The trimesh module (the ``render`` extra), imported on first use."""
    return optional_import("trimesh", "gen2sm's synthetic meshes (gen2sm.data.meshes)")


# --------------------------------------------------------------------------------------------------
# Procedural objects
# --------------------------------------------------------------------------------------------------


def _orient_outward(vertices: np.ndarray, faces: np.ndarray, center: np.ndarray) -> np.ndarray:
    """Flip faces whose normal points towards ``center`` (valid for convex parts around it)."""
    tri = vertices[faces]
    normal = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    outward = np.einsum("ij,ij->i", normal, tri.mean(axis=1) - center) >= 0
    faces = faces.copy()
    faces[~outward] = faces[~outward][:, ::-1]
    return faces


def _grid_faces(n_rows: int, n_cols: int, offset: int, wrap: bool = False) -> np.ndarray:
    """Triangles of a ``(n_rows + 1) x n_cols`` vertex grid (``n_cols + 1`` unless ``wrap``)."""
    width = n_cols if wrap else n_cols + 1
    i, j = np.meshgrid(np.arange(n_rows), np.arange(n_cols), indexing="ij")
    a = i * width + j
    b = i * width + (j + 1) % width if wrap else a + 1
    c, d = a + width, b + width
    tris = np.concatenate([np.stack([a, b, d], -1), np.stack([a, d, c], -1)], axis=0)
    return tris.reshape(-1, 3) + offset


def _segments(length: float, edge: float, minimum: int = 1) -> int:
    return max(minimum, int(math.ceil(length / edge)))


def _box(size: np.ndarray, edge: float) -> tuple[np.ndarray, np.ndarray]:
    """Box centred at the origin; each side a grid with its own vertices (sharp edges)."""
    half = 0.5 * np.asarray(size, dtype=np.float64)
    counts = [_segments(s, edge) for s in size]
    vertices, faces = [], []
    n = 0
    for axis in range(3):
        u_ax, v_ax = [a for a in range(3) if a != axis]
        us = np.linspace(-half[u_ax], half[u_ax], counts[u_ax] + 1)
        vs = np.linspace(-half[v_ax], half[v_ax], counts[v_ax] + 1)
        uu, vv = np.meshgrid(us, vs, indexing="ij")
        for sign in (-1.0, 1.0):
            p = np.zeros((uu.size, 3))
            p[:, axis] = sign * half[axis]
            p[:, u_ax] = uu.ravel()
            p[:, v_ax] = vv.ravel()
            vertices.append(p)
            faces.append(_grid_faces(counts[u_ax], counts[v_ax], n))
            n += len(p)
    v, f = np.concatenate(vertices), np.concatenate(faces)
    return v, _orient_outward(v, f, np.zeros(3))


def _disc(radius: float, z: float, n_around: int, edge: float, offset: int) -> tuple[np.ndarray, np.ndarray]:
    """Flat disc at height ``z`` as rings around a centre vertex (rim matches a side's rim)."""
    n_rings = _segments(radius, edge)
    angles = np.linspace(0.0, 2.0 * np.pi, n_around, endpoint=False)
    radii = np.linspace(0.0, 1.0, n_rings + 1)[1:] * radius
    rings = np.stack(
        [
            np.outer(radii, np.cos(angles)).ravel(),
            np.outer(radii, np.sin(angles)).ravel(),
            np.full(radii.size * n_around, z),
        ],
        axis=-1,
    )
    vertices = np.concatenate([[[0.0, 0.0, z]], rings])
    j = np.arange(n_around)
    fan = np.stack([np.zeros(n_around, dtype=np.int64), 1 + j, 1 + (j + 1) % n_around], -1)
    faces = [fan + offset]
    if n_rings > 1:
        faces.append(_grid_faces(n_rings - 1, n_around, offset + 1, wrap=True))
    return vertices, np.concatenate(faces)


def _cylinder(
    radius: float, height: float, edge: float, top_radius: float | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Cylinder (a truncated cone with ``top_radius``, a cone if 0) along z, centred, capped."""
    top = radius if top_radius is None else top_radius
    n_around = _segments(2.0 * np.pi * radius, edge, minimum=16)
    n_up = _segments(math.hypot(height, radius - top), edge)
    angles = np.linspace(0.0, 2.0 * np.pi, n_around, endpoint=False)
    t = np.linspace(0.0, 1.0, n_up + 1)
    ring_r = radius + (top - radius) * t
    ring_z = -0.5 * height + height * t
    side = np.stack(
        [
            np.outer(ring_r, np.cos(angles)).ravel(),
            np.outer(ring_r, np.sin(angles)).ravel(),
            np.repeat(ring_z, n_around),
        ],
        axis=-1,
    )
    vertices = [side]
    faces = [_grid_faces(n_up, n_around, 0, wrap=True)]
    n = len(side)
    caps = [(radius, -0.5 * height)] + ([(top, 0.5 * height)] if top > 0 else [])
    for cap_r, cap_z in caps:
        v, f = _disc(cap_r, cap_z, n_around, edge, n)
        vertices.append(v)
        faces.append(f)
        n += len(v)
    v, f = np.concatenate(vertices), np.concatenate(faces)
    tri = v[f]
    keep = np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1) > 1e-12
    return v, _orient_outward(v, f[keep], np.zeros(3))


def _ellipsoid(radii: np.ndarray, edge: float) -> tuple[np.ndarray, np.ndarray]:
    """Ellipsoid centred at the origin from a uniformly subdivided icosphere."""
    r = float(np.max(radii))
    subdivisions = int(np.clip(math.ceil(math.log2(max(1.1 * r / edge, 1.0))), 1, 5))
    sphere = _trimesh().creation.icosphere(subdivisions=subdivisions, radius=1.0)
    v = np.asarray(sphere.vertices, dtype=np.float64) * np.asarray(radii)
    return v, _orient_outward(v, np.asarray(sphere.faces, dtype=np.int64), np.zeros(3))


def _random_rotation(rng: np.random.Generator) -> np.ndarray:
    q = rng.normal(size=4)
    q /= np.linalg.norm(q)
    w, x, y, z = q
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def _part_geometry(kind: str, dims: np.ndarray, edge: float) -> tuple[np.ndarray, np.ndarray]:
    if kind == "box":
        return _box(dims, edge)
    if kind == "cylinder":
        return _cylinder(dims[0], dims[1], edge)
    if kind == "cone":  # slightly blunt, so that the tip is not thinner than a pixel
        return _cylinder(dims[0], dims[1], edge, top_radius=0.15 * dims[0])
    return _ellipsoid(dims, edge)


def _pattern(
    points: np.ndarray, kind: str, direction: np.ndarray, frequency: float, phase: float
) -> np.ndarray:
    """Per-vertex brightness factor in {0.5, 1.0}: stripes or a 3-D checker of the position."""
    if kind == "stripes":
        on = np.sin(2.0 * np.pi * frequency * points @ direction + phase) >= 0.0
    else:
        cells = np.floor(frequency * points + phase / (2.0 * np.pi)).astype(np.int64)
        on = cells.sum(axis=1) % 2 == 0
    return np.where(on, 1.0, 0.5)


def procedural_object(seed: int, n_parts: int | None = None) -> trimesh.Trimesh:
    """A seeded, deterministic, clearly asymmetric, textured object made of primitives.

    The object is the concatenation of ``n_parts`` primitives (boxes, cylinders, cones, ellipsoids)
    of random sizes and orientations: a body at the origin and parts attached at random points of the
    surface of earlier parts, hence off-axis. Each part has its own colour (hues spread around the
    colour wheel) modulated by a stripe or checker pattern of the vertex position; the parts are
    meshed finely (edges of at most about 0.03 units) so the pattern shows through per-vertex
    colours. Colours are saturated and at most 230 per channel, well apart from the white
    background. Flat sides have their own vertices, so boxes and caps render with sharp edges.

    Args:
        seed: non-negative integer; the same seed gives the identical mesh on every call.
        n_parts: number of primitives, 3 to 16; ``None`` draws 3 to 6 from the seed.

    Returns:
        A :class:`trimesh.Trimesh` with per-vertex colours (``visual.kind == "vertex"``), normalised
        (:func:`normalise_mesh`: bounding-box centre at the origin, largest side 1), z-up, with
        ``metadata["name"] == f"procedural:{seed}"``.

    Raises:
        ValueError: if ``seed`` is not a non-negative integer or ``n_parts`` not an integer in [3, 16].
        gen2sm._optional.MissingExtraError: trimesh is not installed (``pip install "gen2sm[render]"``).

    Example:
        >>> mesh = procedural_object(7)
        >>> bool(abs(mesh.extents.max() - 1.0) < 1e-9), mesh.visual.kind
        (True, 'vertex')
    """
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or int(seed) < 0:
        raise ValueError(f"seed must be a non-negative integer, got {seed!r}")
    seed = int(seed)
    rng = np.random.default_rng([seed, 0x6E2])
    if n_parts is None:
        n_parts = int(rng.integers(3, 7))
    else:
        n_parts = check_positive_int(n_parts, "n_parts")
        if not 3 <= n_parts <= 16:
            raise ValueError(f"n_parts must be in [3, 16] (fewer parts may be symmetric), got {n_parts}")
    parts = _layout(rng, n_parts)
    mesh = normalise_mesh(_coloured_mesh(parts))
    mesh.metadata["name"] = f"procedural:{seed}"
    return mesh


#: the kinds of primitive a limb or knob can be
_PART_KINDS = ("box", "cylinder", "cone", "ellipsoid")


def _layout(rng: np.random.Generator, n_parts: int) -> list[dict[str, Any]]:
    """Every part's shape, size, orientation, position, colour and pattern, drawn in order from ``rng``.

    The first part is the body at the origin; each later one is attached to an earlier part
    (:func:`_attached_part`). Each part's colour and pattern are drawn right after its shape.
    """
    hue0 = rng.random()
    parts: list[dict[str, Any]] = []
    for i in range(n_parts):
        part = _body(rng) if i == 0 else _attached_part(rng, parts)
        hue = (hue0 + i * 0.618034) % 1.0
        colour = colorsys.hsv_to_rgb(hue, rng.uniform(0.55, 0.9), rng.uniform(0.65, 0.9))
        direction = rng.normal(size=3)
        pattern = dict(
            kind="stripes" if rng.random() < 0.6 else "checker",
            direction=direction / np.linalg.norm(direction),
            frequency=rng.uniform(4.0, 7.0),
            phase=rng.uniform(0.0, 2.0 * np.pi),
        )
        part.update(colour=colour, pattern=pattern)
        parts.append(part)
    return parts


def _body(rng: np.random.Generator) -> dict[str, Any]:
    """The body: a box, cylinder or ellipsoid at the origin, randomly oriented."""
    kind = ("box", "box", "cylinder", "ellipsoid")[int(rng.integers(4))]
    if kind == "box":
        dims = rng.uniform(0.3, 0.7, size=3)
    elif kind == "cylinder":
        dims = np.array([rng.uniform(0.15, 0.3), rng.uniform(0.4, 0.8)])
    else:
        dims = rng.uniform(0.18, 0.35, size=3)
    rotation = _random_rotation(rng)
    return dict(kind=kind, dims=dims, rotation=rotation, center=np.zeros(3))


def _attached_part(rng: np.random.Generator, parts: list[dict[str, Any]]) -> dict[str, Any]:
    """A limb or knob attached at a random surface point of an earlier part, sticking out of it.

    The anchor is a vertex of the parent's coarse mesh (edges of 0.05); cylinders and cones point
    their axis away from the parent (tilted), other parts are pushed out along the anchor direction.
    """
    kind = _PART_KINDS[int(rng.integers(len(_PART_KINDS)))]
    if kind == "box":
        dims = rng.uniform(0.12, 0.4, size=3)
    elif kind == "cylinder":
        dims = np.array([rng.uniform(0.05, 0.13), rng.uniform(0.3, 0.7)])
    elif kind == "cone":
        dims = np.array([rng.uniform(0.08, 0.18), rng.uniform(0.25, 0.55)])
    else:
        dims = rng.uniform(0.08, 0.22, size=3)
    target = parts[int(rng.integers(len(parts)))]
    coarse, _ = _part_geometry(target["kind"], target["dims"], 0.05)
    anchor = coarse[int(rng.integers(len(coarse)))] @ target["rotation"].T + target["center"]
    out = anchor - target["center"]
    out /= max(float(np.linalg.norm(out)), 1e-9)
    if kind in ("cylinder", "cone"):  # the axis points away from the parent, tilted
        axis = out + 0.5 * rng.normal(size=3)
        axis /= np.linalg.norm(axis)
        rotation = _random_rotation(rng)
        helper = rotation[:, 0] - (rotation[:, 0] @ axis) * axis
        helper /= np.linalg.norm(helper)
        rotation = np.stack([helper, np.cross(axis, helper), axis], axis=1)
        center = anchor + axis * 0.35 * dims[1]
    else:
        rotation = _random_rotation(rng)
        center = anchor + out * 0.3 * float(np.min(dims))
    return dict(kind=kind, dims=dims, rotation=rotation, center=center)


def _coloured_mesh(parts: list[dict[str, Any]]) -> trimesh.Trimesh:
    """The parts meshed with edges of about 0.03 of the final (normalised) size, with per-vertex colours.

    The scale of the final normalisation is read from the coarse layout first, so that the mesh
    resolution and the patterns are set in normalised units.
    """
    lo, hi = np.full(3, np.inf), np.full(3, -np.inf)
    for p in parts:
        v, _ = _part_geometry(p["kind"], p["dims"], 0.05)
        w = v @ p["rotation"].T + p["center"]
        lo, hi = np.minimum(lo, w.min(0)), np.maximum(hi, w.max(0))
    scale = 1.0 / float(np.max(hi - lo))
    offset = 0.5 * (lo + hi)
    edge = 0.03 / scale

    vertices, faces, colours = [], [], []
    n = 0
    for p in parts:
        v, f = _part_geometry(p["kind"], p["dims"], edge)
        w = v @ p["rotation"].T + p["center"]
        pat = p["pattern"]
        shade = _pattern((w - offset) * scale, pat["kind"], pat["direction"], pat["frequency"], pat["phase"])
        rgb = np.clip(np.asarray(p["colour"])[None, :] * shade[:, None], 0.0, 0.9)
        vertices.append(w)
        faces.append(f + n)
        colours.append(np.concatenate([to_uint8(rgb), np.full((len(w), 1), 255.0)], axis=1))
        n += len(w)
    return _trimesh().Trimesh(
        vertices=np.concatenate(vertices),
        faces=np.concatenate(faces),
        vertex_colors=np.concatenate(colours).astype(np.uint8),
        process=False,
    )


# --------------------------------------------------------------------------------------------------
# Mesh loading, saving and normalisation
# --------------------------------------------------------------------------------------------------


def normalise_mesh(mesh: MeshLike) -> MeshLike:
    """Centre and scale a mesh into the unit cube :math:`[-0.5, 0.5]^3`.

    Translates so that the axis-aligned bounding-box centre is at the origin and scales uniformly so
    that the largest bounding-box side is 1 (Zero123/Objaverse convention). Orientation is kept.

    Args:
        mesh: a :class:`trimesh.Trimesh` or :class:`trimesh.Scene` (transforms of its graph count).

    Returns:
        A normalised copy of the same type; the input is not modified. Visuals (vertex colours,
        textures) and metadata are kept.

    Raises:
        ValueError: if ``mesh`` is not a Trimesh/Scene, is empty or has zero extent.
    """
    trimesh = _trimesh()
    if not isinstance(mesh, (trimesh.Trimesh, trimesh.Scene)):
        raise ValueError(f"mesh must be a trimesh.Trimesh or trimesh.Scene, got {type(mesh).__name__}")
    bounds = mesh.bounds
    if bounds is None or not np.all(np.isfinite(bounds)):
        raise ValueError("mesh is empty (no vertices); cannot normalise it")
    extent = float(np.max(bounds[1] - bounds[0]))
    if not extent > 0.0:
        raise ValueError("mesh has zero extent (all vertices coincide); cannot normalise it")
    transform = np.eye(4)
    transform[:3, :3] /= extent
    transform[:3, 3] = -0.5 * (bounds[0] + bounds[1]) / extent
    out = mesh.copy()
    out.apply_transform(transform)
    if isinstance(mesh, trimesh.Trimesh):
        out.metadata.update(mesh.metadata)
    return out


_Y_UP_TO_Z_UP = np.array([[1.0, 0, 0, 0], [0, 0, -1, 0], [0, 1, 0, 0], [0, 0, 0, 1]])


def pybullet_path(name: str) -> Path:
    """The file of ``pybullet_data`` a name ``"pybullet:PATH"`` (or a bare ``PATH``) points to, e.g.
    ``"pybullet:lego/lego.obj"``: the meshes of that package serve as out-of-distribution objects.

    Raises:
        ValueError: the file is not in ``pybullet_data``, or pybullet is not installed
            (:class:`gen2sm._optional.MissingExtraError`, naming the ``render`` extra).
    """
    relative = name[len("pybullet:"):] if name.startswith("pybullet:") else name
    pybullet_data = optional_import("pybullet_data", f"the mesh {name!r} (pybullet's data files)",
                                    hint="or pass the path of a mesh file")
    path = Path(pybullet_data.getDataPath()) / relative
    if not path.is_file():
        raise ValueError(f"pybullet_data has no {relative}; reinstall with `pip install pybullet`, or pass a mesh file")
    return path


def _duck_path() -> Path:
    return pybullet_path("duck.obj")


def _as_single(loaded: Any, source: str) -> MeshLike:
    """Trimesh if the loaded object holds one triangle mesh, else a Scene of its triangle meshes."""
    trimesh = _trimesh()
    if isinstance(loaded, trimesh.Trimesh):
        mesh = loaded
    elif isinstance(loaded, trimesh.Scene):
        names = [
            node
            for node in loaded.graph.nodes_geometry
            if isinstance(loaded.geometry.get(loaded.graph[node][1]), trimesh.Trimesh)
        ]
        if not names:
            raise ValueError(f"{source} holds no triangle mesh")
        if len(names) == 1:
            transform, geometry_name = loaded.graph[names[0]]
            mesh = loaded.geometry[geometry_name].copy()
            mesh.apply_transform(transform)
        else:
            return loaded
    else:
        raise ValueError(f"{source} holds no triangle mesh (got {type(loaded).__name__})")
    if len(mesh.faces) == 0:
        raise ValueError(f"{source} holds a mesh without faces")
    return mesh


def load_mesh(path_or_name: str | os.PathLike, up: str = "z") -> MeshLike:
    """Load a mesh by name or file, z-up and normalised.

    Names: ``"duck"`` is the textured duck of ``pybullet_data`` (``duck.obj`` with ``duckCM.png``,
    a y-up file, rotated to z-up so that it stands on its feet at low z); ``"procedural:<seed>"`` is
    :func:`procedural_object` ``(seed)``; ``"pybullet:<path>"`` is that file of ``pybullet_data``
    (:func:`pybullet_path`), read as a file, e.g. ``"pybullet:lego/lego.obj"``. Anything else is a file path read by trimesh: OBJ (with its
    ``.mtl`` and texture images next to it), GLB/GLTF, PLY, ... Textures and vertex colours are kept.

    Args:
        path_or_name: a name of :data:`MESH_NAMES` or the path of a mesh file.
        up: the up axis of the file, ``"z"`` (kept) or ``"y"`` (rotated by +90° about x, so that
            +y becomes +z, right-handed; glTF files from the wild are usually y-up). Ignored for
            names, which know their orientation.

    Returns:
        A :class:`trimesh.Trimesh` when the file holds one mesh, else a :class:`trimesh.Scene`;
        normalised (:func:`normalise_mesh`), with ``metadata["name"]`` set to the name or the file
        name.

    Raises:
        ValueError: unknown name or missing file (the message lists the names), unreadable file,
            a file without triangles, a bad ``up``, or pybullet missing for ``"duck"``
            (:class:`gen2sm._optional.MissingExtraError`, a ValueError that names the ``render``
            extra, as it does when trimesh is missing).
    """
    if not isinstance(path_or_name, (str, os.PathLike)):
        raise ValueError(
            f"path_or_name must be a mesh name or a file path, got {type(path_or_name).__name__}"
        )
    if up not in ("z", "y"):
        raise ValueError(f"up must be 'z' or 'y' (the up axis of the file), got {up!r}")
    text = os.fspath(path_or_name)
    if isinstance(path_or_name, str) and text.startswith("procedural:"):
        seed_text = text.split(":", 1)[1]
        if not seed_text.strip().isdigit():
            raise ValueError(
                f"procedural meshes are named 'procedural:<non-negative integer seed>', got {text!r}"
            )
        return procedural_object(int(seed_text))
    if isinstance(path_or_name, str) and text == "duck":
        path, up, name = _duck_path(), "y", "duck"
    elif isinstance(path_or_name, str) and text.startswith("pybullet:"):
        path = pybullet_path(text)
        name = path.name
    else:
        path = Path(text)
        name = path.name
        if not path.is_file():
            raise ValueError(
                f"unknown mesh {text!r}: not a known name and no such file; known names are "
                f"{', '.join(repr(n) for n in MESH_NAMES)}, and the path of an OBJ/GLB/GLTF/PLY file "
                "also works"
            )
    try:
        loaded = _trimesh().load(str(path))
    except Exception as exc:  # trimesh raises many exception types on bad files
        raise ValueError(f"could not read mesh file {name!r}: {exc}") from exc
    mesh = _as_single(loaded, f"mesh file {name!r}")
    if up == "y":
        mesh = mesh.copy()
        mesh.apply_transform(_Y_UP_TO_Z_UP)
    mesh = normalise_mesh(mesh)
    mesh.metadata["name"] = name
    return mesh


def save_mesh(mesh: MeshLike, path: str | os.PathLike) -> None:
    """Write a mesh to ``.obj`` (with ``.mtl``/texture files next to it when textured) or ``.glb``.

    Vertex colours are kept in both formats; coordinates are written as they are (no axis change),
    so :func:`load_mesh` ``(path)`` with the default ``up="z"`` reads the object back in the same
    frame.

    Args:
        mesh: a :class:`trimesh.Trimesh` or :class:`trimesh.Scene`.
        path: destination; its suffix (``.obj`` or ``.glb``) picks the format. The folder must exist.

    Raises:
        ValueError: on another suffix, a non-mesh input or a missing folder.
    """
    trimesh = _trimesh()
    if not isinstance(mesh, (trimesh.Trimesh, trimesh.Scene)):
        raise ValueError(f"mesh must be a trimesh.Trimesh or trimesh.Scene, got {type(mesh).__name__}")
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in (".obj", ".glb"):
        raise ValueError(f"save_mesh writes .obj or .glb files, got {path.name!r}")
    if not path.parent.is_dir():
        raise ValueError(f"the folder of {path.name!r} does not exist")
    if suffix == ".obj":
        mesh.export(str(path), file_type="obj", include_normals=True)
    else:
        mesh.export(str(path), file_type="glb")
