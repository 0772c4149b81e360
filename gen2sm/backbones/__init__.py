"""Novel-view diffusion backbones: the models that score (and by default generate) the views.

One file per role: ``base.py`` (the interface), ``zero123.py`` (the latent-space Zero123 family),
``pixel.py`` (gen2sm's own pixel-space models with camera pathways), ``pathways.py`` (their ray
maps, proxy warp, depth splat and FiLM), ``splat.py`` (forward splatting), ``depth.py`` (the small
depth network of the splat), ``camera.py`` (Zero123's camera vector), ``sampling.py``
(classifier-free guidance and the DDIM loop both model kinds share), ``zero123_io.py`` (folder
layouts, constants, checks), ``shipped.py`` (the architecture and loader of the model gen2sm
ships), ``auto.py`` (load whichever kind a folder holds), ``convert.py`` (original checkpoints →
folders) and ``oracle.py`` (the test-only exact renderer). The classes are imported lazily, so
importing the package imports neither diffusers nor a renderer.
"""

from gen2sm.backbones.base import Capabilities, Condition, GeneratedViews, NovelViewBackbone

__all__ = ["Capabilities", "Condition", "GeneratedViews", "NovelViewBackbone", "OracleBackbone", "PixelBackbone", "Zero123Backbone"]


def __getattr__(name: str):  # lazy: importing the package must not import renderers or diffusers
    if name == "OracleBackbone":
        from gen2sm.backbones.oracle import OracleBackbone

        return OracleBackbone
    if name == "PixelBackbone":
        from gen2sm.backbones.pixel import PixelBackbone

        return PixelBackbone
    if name == "Zero123Backbone":
        from gen2sm.backbones.zero123 import Zero123Backbone

        return Zero123Backbone
    raise AttributeError(f"module 'gen2sm.backbones' has no attribute {name!r}")
