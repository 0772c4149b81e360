"""Novel-view diffusion backbones: the interface, the test-only oracle, and the Zero123 family."""

from gen2sm.backbones.base import Capabilities, Condition, GeneratedViews, NovelViewBackbone

__all__ = ["Capabilities", "Condition", "GeneratedViews", "NovelViewBackbone", "OracleBackbone"]


def __getattr__(name: str):  # lazy: importing the package must not import renderers or diffusers
    if name == "OracleBackbone":
        from gen2sm.backbones.oracle import OracleBackbone

        return OracleBackbone
    raise AttributeError(name)
