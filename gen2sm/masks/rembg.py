r"""``rembg``: a learned background remover (the ``rembg`` package, its model file on your machine).

``rembg`` (``pip install rembg``; not a gen2sm dependency) runs a salient-object network (U²-Net,
ISNet, BiRefNet, …) through onnxruntime. gen2sm never downloads its model: pass ``model_path``, the
``.onnx`` file you fetched (rembg's README lists them; ``u2net.onnx`` is the default model; the
file's stem is rembg's model name), and rembg's session for that model is made to read that very
file (no environment variable is set, nothing is looked up elsewhere). A ready ``session`` — any
object whose ``predict(PIL.Image)`` returns a list of ``L``-mode PIL masks, as rembg's sessions do —
can be given instead (tests give a stand-in). The network's soft mask is thresholded at
``threshold`` (0..1) and checked like every automatic mask (:func:`gen2sm.masks.base.check_mask`).

In a configuration: ``masker=rembg masker.model_path=FILE`` (``gen2sm/configs/masker/rembg.yaml``).
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np

from gen2sm.masks.base import Masker
from gen2sm.pixels import to_float

__all__ = ["RembgMasker", "rembg_session"]


def rembg_session(model_path: str | os.PathLike) -> Any:
    """rembg's session for the model named by the file's stem, reading that ``.onnx`` file.

    The model's session class (``rembg.sessions.sessions_class``) is subclassed so that its
    ``download_models`` returns ``model_path`` itself: rembg neither downloads nor looks in its
    home folder, and no environment variable is changed. The session options are made as
    ``rembg.new_session`` makes them (``OMP_NUM_THREADS`` threads when set).

    Raises:
        ImportError: ``rembg`` not installed (the message says how to install it).
        ValueError: rembg knows no model of that name.
    """
    try:
        import onnxruntime as ort
        from rembg.sessions import sessions_class
    except ImportError as exc:
        raise ImportError("masker=rembg needs the rembg package: pip install rembg (and its onnxruntime)") from exc
    path = Path(model_path).resolve()
    found = [c for c in sessions_class if c.name() == path.stem]
    if not found:
        raise ValueError(f"rembg knows no model {path.stem!r} (the stem of {path.name}); name the file as rembg's README "
                         "names its model (e.g. u2net.onnx, isnet-general-use.onnx)")
    local = type(found[0].__name__, (found[0],), {"download_models": classmethod(lambda cls, *a, **k: str(path))})
    options = ort.SessionOptions()
    if "OMP_NUM_THREADS" in os.environ:
        threads = int(os.environ["OMP_NUM_THREADS"])
        options.inter_op_num_threads = options.inter_op_num_threads or threads
        options.intra_op_num_threads = options.intra_op_num_threads or threads
    return local(path.stem, options)


class RembgMasker(Masker):
    """A learned background remover through ``rembg`` (module docstring).

    Args:
        model_path: the model's ``.onnx`` file (its stem is rembg's model name, e.g. ``u2net``).
        session: a rembg session (or a stand-in with the same ``predict``) instead of ``model_path``.
        threshold: the soft mask's threshold, in [0, 1].

    Raises:
        ValueError: neither or both of ``model_path`` and ``session``, a missing model file, or a bad threshold.
        ImportError: ``model_path`` given and ``rembg`` not installed (the message says how to install it).

    Example:
        ``RembgMasker(model_path="~/models/u2net.onnx")``, or ``masker=rembg masker.model_path=FILE`` in a configuration.
    """

    name = "rembg"

    def __init__(self, model_path: str | os.PathLike | None = None, session: Any = None, threshold: float = 0.5) -> None:
        if (model_path is None) == (session is None):
            raise ValueError("RembgMasker needs model_path (the model's .onnx file on this machine, e.g. u2net.onnx) "
                             "or a session, not both and not neither; gen2sm never downloads a model")
        if not 0.0 <= float(threshold) <= 1.0:
            raise ValueError(f"threshold must be in [0, 1], got {threshold}")
        self.threshold = float(threshold)
        self.model_path = None if model_path is None else Path(os.path.expanduser(str(model_path)))
        if session is None:
            if not self.model_path.is_file():
                raise ValueError(f"the rembg model file {self.model_path} does not exist; download it yourself (rembg's README "
                                 "lists the models) and pass its path")
            session = rembg_session(self.model_path)
        if not callable(getattr(session, "predict", None)):
            raise ValueError(f"a rembg session has a predict(image) method; got {type(session).__name__}")
        self.session = session

    def identity(self) -> dict:
        return {"name": self.name, "model": None if self.model_path is None else self.model_path.name, "threshold": self.threshold}

    def segment(self, rgb: np.ndarray) -> np.ndarray:
        from PIL import Image

        masks = self.session.predict(Image.fromarray(rgb))
        if not masks:
            return np.zeros(rgb.shape[:2], bool)
        soft = np.max([to_float(m.convert("L").resize((rgb.shape[1], rgb.shape[0])), np.float64) for m in masks], 0)
        return soft >= self.threshold
