"""Data for gen2sm: posed datasets and their pairs, synthetic objects and their renders, view banks.

* posed datasets (:mod:`gen2sm.data.datasets`: E2VG's GSO and NAVI sets, :mod:`gen2sm.data.e2vg`;
  gen2sm's folder format and COLMAP models, :mod:`gen2sm.data.folder`) and the pairs sampled from
  them (:mod:`gen2sm.data.pose_pairs`) — these need no renderer;
* synthetic objects (:mod:`gen2sm.data.meshes`), their headless renders (:mod:`gen2sm.data.synthetic`),
  synthetic pairs (:mod:`gen2sm.data.pairs`) and rendered view banks (:mod:`gen2sm.data.view_bank`) —
  these render with the ``render`` extra (``pip install "gen2sm[render]"``).

The names below are those of :mod:`gen2sm.data.synthetic`, imported on first use, so importing this
package (and a dataset reader in it) never imports a renderer.
"""

__all__ = ["MESH_NAMES", "Render", "Renderer", "load_mesh", "normalise_mesh", "procedural_object", "read_render_meta",
           "save_mesh", "save_render"]


def __getattr__(name: str):  # lazy: reading a dataset must not import trimesh or pyrender
    if name in __all__:
        import importlib

        return getattr(importlib.import_module("gen2sm.data.synthetic"), name)
    raise AttributeError(f"module 'gen2sm.data' has no attribute {name!r}")
