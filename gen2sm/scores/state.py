"""What a score prepares for one reference, reused by every query, and its on-disk format.

A :class:`ReferenceState` holds the reference view, its elevation, who made it (the score's class
and the backbone's identity, checked before reuse) and the score's own tensors and settings. The
two-side score's **intermediate views** are reachable as a typed attribute,
:attr:`ReferenceState.views` (:class:`IntermediateViews`).

On-disk format (version :data:`STATE_VERSION`), written by :meth:`ReferenceState.save` into a
folder and read by :meth:`ReferenceState.load` without unpickling anything::

    state.safetensors
        reference.*            the reference View's tensors (image, mask, ...; View.state_tensors)
        state.<key>            every entry of ReferenceState.tensors, e.g.
          reference.cond.<k>     the reference's encoding (one-side, generate-and-match)
          views.image            (N, 3, S, S) uint8: the generated intermediate views (two-side)
          views.x0               (N, *latent) float32: their target latents
          views.cond.<k>         their encodings as conditions (the backbone's Condition tensors)
    state.json
        {"version": 1, "score": <class path>, "backbone": <identity>, "elevation": <degrees>,
         "reference": <View.state_info>, "info": {"config": <score settings>,
         "views": {"elevation": [N], "azimuth": [N], "meta": [N dicts]},
         "generator": <identity of the generator that made the views>,
         "generator_license": <its licence> (two-side)}}
    intermediate_views.png     a contact sheet of views.image, for people (not read back)

Files are written to temporary names and renamed, so an interrupted save never leaves a
half-written state.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import torch
from safetensors.torch import load_file, save_file

from gen2sm.backbones.base import Condition, NovelViewBackbone
from gen2sm.images import View
from gen2sm.pixels import to_uint8

__all__ = ["STATE_VERSION", "IntermediateViews", "ReferenceState", "class_path"]

STATE_VERSION = 1

#: key prefixes and names of the intermediate views in ReferenceState.tensors / .info
_VIEWS_IMAGE, _VIEWS_X0, _VIEWS_COND, _VIEWS_INFO = "views.image", "views.x0", "views.cond.", "views"


def class_path(obj: Any) -> str:
    """``module.QualifiedName`` of an object's class (how states record the score that made them)."""
    cls = type(obj)
    return f"{cls.__module__}.{cls.__qualname__}"


@dataclasses.dataclass
class IntermediateViews:
    """The reference generated at ``N`` intermediate viewpoints, as the two-side score stores them.

    Attributes:
        elevation: ``(N,)`` float64 absolute elevations, degrees.
        azimuth: ``(N,)`` float64 azimuths relative to the reference, degrees.
        images: ``(N, 3, S, S)`` uint8 generated images (8-bit, as the official code re-reads PNGs).
        x0: ``(N, *latent)`` float32 target latents of the images.
        cond: their encodings as conditions (``N`` rows).
        meta: one metadata dict per view (e.g. the oracle's true viewpoint).
    """

    elevation: torch.Tensor
    azimuth: torch.Tensor
    images: torch.Tensor
    x0: torch.Tensor
    cond: Condition
    meta: list[dict]

    def __len__(self) -> int:
        return int(self.elevation.numel())

    def to(self, device: torch.device | str) -> IntermediateViews:
        """A copy with the latents and conditions on ``device`` (viewpoints and images stay on the CPU)."""
        return dataclasses.replace(self, x0=self.x0.to(device).float(), cond=self.cond.to(device))

    def state_tensors(self) -> dict[str, torch.Tensor]:
        """The entries of :attr:`ReferenceState.tensors` that hold these views."""
        tensors = {_VIEWS_IMAGE: self.images, _VIEWS_X0: self.x0.float().cpu()}
        tensors.update(self.cond.state_tensors(_VIEWS_COND))
        return tensors

    def state_info(self) -> dict[str, Any]:
        """The entry of :attr:`ReferenceState.info` that holds their viewpoints and metadata."""
        return {"elevation": self.elevation.tolist(), "azimuth": self.azimuth.tolist(), "meta": list(self.meta)}


@dataclasses.dataclass
class ReferenceState:
    """Everything a score prepared for one reference image, reused by every query.

    Attributes:
        reference: the reference :class:`View`.
        elevation: reference elevation used, degrees.
        score: class path of the score that made the state.
        backbone: identity of the backbone that made it (:meth:`NovelViewBackbone.identity`).
        tensors: score-specific tensors (format in the module docstring).
        info: score-specific JSON-serialisable data (settings, intermediate viewpoints).
    """

    reference: View
    elevation: float
    score: str
    backbone: dict
    tensors: dict[str, torch.Tensor]
    info: dict

    @property
    def views(self) -> IntermediateViews | None:
        """The intermediate views (two-side score), or ``None`` for a state without them."""
        if _VIEWS_X0 not in self.tensors or _VIEWS_INFO not in self.info:
            return None
        v = self.info[_VIEWS_INFO]
        return IntermediateViews(
            elevation=torch.tensor(v["elevation"], dtype=torch.float64),
            azimuth=torch.tensor(v["azimuth"], dtype=torch.float64),
            images=self.tensors[_VIEWS_IMAGE],
            x0=self.tensors[_VIEWS_X0],
            cond=Condition.from_state(self.tensors, _VIEWS_COND),
            meta=list(v.get("meta", [])),
        )

    @property
    def generator(self) -> dict | None:
        """Identity of the generator that made the intermediate views (:mod:`gen2sm.generators`), or ``None``."""
        return self.info.get("generator")

    def viewpoints(self) -> list[dict[str, float]]:
        """``[{"elevation": …, "azimuth": …}, …]`` of the intermediate views, degrees (absolute elevation,
        azimuth relative to the reference); empty for a state without them."""
        views = self.info.get(_VIEWS_INFO)
        if not views:
            return []
        return [{"elevation": float(e), "azimuth": float(a)} for e, a in zip(views["elevation"], views["azimuth"])]

    def export_views(self, folder: str | os.PathLike) -> Path:
        """Write the intermediate views in the format ``generator=files`` reads (:mod:`gen2sm.generators.files`).

        The views are written as they are stored (8-bit, already framed for the scorer), so an estimator
        with ``generator=files generator.path=FOLDER`` and the same scorer gives the same estimate.

        Raises:
            ValueError: the state holds no intermediate views.
        """
        from gen2sm.generators.files import write_views

        views = self.views
        if views is None:
            raise ValueError(f"this reference state (score {self.score}) holds no intermediate views to export")
        return write_views(folder, views.images, views.elevation, views.azimuth, framed=True,
                           license=self.info.get("generator_license"), source=json.dumps(self.generator))

    @property
    def n_views(self) -> int:
        """Number of intermediate views (0 for a state without them)."""
        return int(self.tensors[_VIEWS_IMAGE].shape[0]) if _VIEWS_IMAGE in self.tensors else 0

    def check(self, backbone: NovelViewBackbone, score: Any) -> None:
        """Raise if this state was made by another kind of score or another backbone."""
        name = class_path(score)
        if self.score != name:
            raise ValueError(f"this reference state was prepared by score {self.score}, not {name}; prepare it again")
        if self.backbone != backbone.identity():
            raise ValueError(
                "this reference state was prepared with another backbone "
                f"({self.backbone}) than the current one ({backbone.identity()}); prepare it again"
            )

    def save(self, folder: str | os.PathLike) -> Path:
        """Write ``state.safetensors``, ``state.json`` (and a contact sheet of the views) to ``folder``.

        Files are written to temporary names first and renamed, so an interrupted save never leaves
        a half-written state behind.
        """
        folder = Path(folder)
        folder.mkdir(parents=True, exist_ok=True)
        tensors = {"reference." + k: v for k, v in self.reference.state_tensors("").items()}
        tensors.update({"state." + k: v.detach().cpu().contiguous() for k, v in self.tensors.items()})
        info = {
            "version": STATE_VERSION,
            "score": self.score,
            "backbone": self.backbone,
            "elevation": self.elevation,
            "reference": self.reference.state_info(),
            "info": self.info,
        }
        _atomic_write(folder / "state.safetensors", lambda p: save_file(tensors, str(p)))
        _atomic_write(folder / "state.json", lambda p: p.write_text(json.dumps(info, indent=1)))
        if _VIEWS_IMAGE in self.tensors:
            _atomic_write(folder / "intermediate_views.png", lambda p: _contact_sheet(self.tensors[_VIEWS_IMAGE], p))
        return folder

    @classmethod
    def load(cls, folder: str | os.PathLike) -> ReferenceState:
        """Load a state saved by :meth:`save` (safetensors + JSON only; nothing is unpickled)."""
        folder = Path(folder)
        jpath, tpath = folder / "state.json", folder / "state.safetensors"
        if not jpath.is_file() or not tpath.is_file():
            raise ValueError(f"'{folder}' is not a reference state folder (state.json and state.safetensors missing)")
        try:
            info = json.loads(jpath.read_text())
        except json.JSONDecodeError as exc:
            raise ValueError(f"'{jpath}' is not valid JSON: {exc}") from exc
        if info.get("version") != STATE_VERSION:
            raise ValueError(f"'{folder}' has state version {info.get('version')}, expected {STATE_VERSION}")
        tensors = load_file(str(tpath))
        ref = View.from_state({k[len("reference.") :]: v for k, v in tensors.items() if k.startswith("reference.")}, info["reference"], "")
        state = {k[len("state.") :]: v for k, v in tensors.items() if k.startswith("state.")}
        return cls(
            reference=ref,
            elevation=float(info["elevation"]),
            score=info["score"],
            backbone=info["backbone"],
            tensors=state,
            info=info["info"],
        )


def _atomic_write(path: Path, write: Callable[[Path], Any]) -> None:
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix="." + path.name, suffix=path.suffix)
    os.close(fd)
    try:
        write(Path(tmp))
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.remove(tmp)


def _contact_sheet(images: torch.Tensor, path: Path, max_cols: int = 8) -> None:
    from PIL import Image

    imgs = images if images.dtype == torch.uint8 else to_uint8(images)
    n, _, h, w = imgs.shape
    cols = min(max_cols, n)
    rows = math.ceil(n / cols)
    sheet = np.full((rows * h, cols * w, 3), 255, dtype=np.uint8)
    for i in range(n):
        r, c = divmod(i, cols)
        sheet[r * h : (r + 1) * h, c * w : (c + 1) * w] = imgs[i].permute(1, 2, 0).cpu().numpy()
    Image.fromarray(sheet).save(path, format="PNG")
