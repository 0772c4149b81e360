"""Data for gen2sm: objects (:mod:`gen2sm.data.meshes`), headless renders (:mod:`gen2sm.data.synthetic`), pairs."""

from gen2sm.data.synthetic import (
    MESH_NAMES,
    Render,
    Renderer,
    load_mesh,
    normalise_mesh,
    procedural_object,
    read_render_meta,
    save_mesh,
    save_render,
)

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
