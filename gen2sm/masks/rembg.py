r"""``rembg``: a learned background remover (the ``rembg`` package, its model file on your machine).

``rembg`` (``pip install rembg``; not a gen2sm dependency) runs a salient-object network (U²-Net,
ISNet, BiRefNet, …) through onnxruntime. gen2sm never downloads its model: pass ``model_path``, the
``.onnx`` file you fetched (rembg's README lists them; ``u2net.onnx`` is the default model), and it is
loaded from that folder (rembg's ``U2NET_HOME``). A ready ``session`` — any object whose
``predict(PIL.Image)`` returns a list of ``L``-mode PIL masks, as rembg's sessions do — can be given
instead (tests give a stand-in). The network's soft mask is thresholded at ``threshold`` (0..1) and
checked like every automatic mask (:func:`gen2sm.masks.base.check_mask`).
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np

from gen2sm.masks.base import Masker
from gen2sm.pixels import to_float

__all__ = ["RembgMasker"]


class RembgMasker(Masker):
    """A learned background remover through ``rembg`` (module docstring).

    Args:
        model_path: the model's ``.onnx`` file (its stem is rembg's model name, e.g. ``u2net``).
        session: a rembg session (or a stand-in with the same ``predict``) instead of ``model_path``.
        threshold: the soft mask's threshold, in [0, 1].

    Raises:
        ValueError: neither or both of ``model_path`` and ``session``, a missing model file, or a bad threshold.
        ImportError: ``model_path`` given and ``rembg`` not installed (the message says how to install it).
    """

    name = "rembg"

    def __init__(self, model_path: str | os.PathLike | None = None, session: Any = None, threshold: float = 0.5) -> None:
        if (model_path is None) == (session is None):
            raise ValueError("RembgMasker needs model_path (the model's .onnx file on this machine, e.g. u2net.onnx) "
                             "or a session, not both and not neither; gen2sm never downloads a model")
        if not 0.0 <= float(threshold) <= 1.0:
            raise ValueError(f"threshold must be in [0, 1], got {threshold}")
        self.threshold = float(threshold)
        self.model_path = None if model_path is None else Path(model_path)
        if session is None:
            if not self.model_path.is_file():
                raise ValueError(f"the rembg model file {self.model_path} does not exist; download it yourself (rembg's README "
                                 "lists the models) and pass its path")
            try:
                import rembg
            except ImportError as exc:
                raise ImportError("mask=rembg needs the rembg package: pip install rembg (and its onnxruntime)") from exc
            os.environ["U2NET_HOME"] = str(self.model_path.resolve().parent)  # rembg loads <name>.onnx from there
            session = rembg.new_session(self.model_path.stem)
        if not callable(getattr(session, "predict", None)):
            raise ValueError(f"a rembg session has a predict(image) method; got {type(session).__name__}")
        self.session = session

    def config(self) -> dict:
        return {"name": self.name, "model": None if self.model_path is None else self.model_path.name, "threshold": self.threshold}

    def segment(self, rgb: np.ndarray) -> np.ndarray:
        from PIL import Image

        masks = self.session.predict(Image.fromarray(rgb))
        if not masks:
            return np.zeros(rgb.shape[:2], bool)
        soft = np.max([to_float(m.convert("L").resize((rgb.shape[1], rgb.shape[0])), np.float64) for m in masks], 0)
        return soft >= self.threshold
