"""Novel-view diffusion backbones: the interface, the Zero123 family, and the test-only oracle."""

from gen2sm.backbones.base import Capabilities, Condition, GeneratedViews, NovelViewBackbone

__all__ = ["Capabilities", "Condition", "GeneratedViews", "NovelViewBackbone", "OracleBackbone", "Zero123Backbone"]


def __getattr__(name: str):  # lazy: importing the package must not import renderers or diffusers
    if name == "OracleBackbone":
        from gen2sm.backbones.oracle import OracleBackbone

        return OracleBackbone
    if name == "Zero123Backbone":
        from gen2sm.backbones.zero123 import Zero123Backbone

        return Zero123Backbone
    raise AttributeError(f"module 'gen2sm.backbones' has no attribute {name!r}")
