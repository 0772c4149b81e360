"""The novel-view backbone interface: what a score needs from a diffusion model.

A backbone is a :class:`torch.nn.Module` that

* encodes condition images once into a :class:`Condition` (opaque per-image tensors, e.g. CLIP
  embedding and concat latent) and target images into clean latents ``x0``;
* predicts the noise of a noisy target latent given a condition and a **camera delta** from the
  condition view to the target view — :meth:`NovelViewBackbone.predict_noise`, differentiable in the
  delta, never forcing ``no_grad``;
* generates novel views — :meth:`NovelViewBackbone.generate`.

Conventions at this interface (one internal relative-pose type, converted to each model's own
embedding in one place per backbone):

* angles in **radians**: ``d_elevation = elevation_target - elevation_condition`` (positive = the
  target camera is higher), ``d_azimuth = azimuth_target - azimuth_condition`` (counter-clockwise
  seen from +z), ``d_radius = radius_target - radius_condition``;
* ``cond_elevation``: the absolute elevation of the condition view (radians), which models such as
  Stable Zero123 need; backbones that do not need it ignore it;
* images are ``(B, 3, H, W)`` float in [0, 1] on white; backbones resize to their own size;
* everything returned for score arithmetic is ``float32`` whatever the model dtype.

Capabilities describe what a backbone can do, so scores can refuse what
they cannot use instead of silently producing nonsense.
"""

from __future__ import annotations

import dataclasses
from abc import ABC, abstractmethod
from collections.abc import Iterator, Mapping, Sequence
from typing import Any, Literal

import torch

__all__ = ["Capabilities", "Condition", "GeneratedViews", "NovelViewBackbone", "resolve_dtype", "resolve_device"]

#: dtype names accepted wherever a model dtype is given (configs, the command line)
DTYPE_NAMES = {
    "float32": torch.float32, "fp32": torch.float32, "float16": torch.float16, "fp16": torch.float16,
    "bfloat16": torch.bfloat16, "bf16": torch.bfloat16,
}


def resolve_dtype(dtype: torch.dtype | str) -> torch.dtype:
    """A torch dtype from a dtype or its name (``"float32"``, ``"fp16"``, ``"bf16"``, ...).

    Raises:
        ValueError: an unknown name.
    """
    if isinstance(dtype, torch.dtype):
        return dtype
    if str(dtype) not in DTYPE_NAMES:
        raise ValueError(f"dtype must be one of {sorted(DTYPE_NAMES)}, got {dtype!r}")
    return DTYPE_NAMES[str(dtype)]


def resolve_device(device: torch.device | str) -> torch.device:
    """A torch device; ``"auto"`` is CUDA when available, else the CPU."""
    if str(device) == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    return torch.device(device)


@dataclasses.dataclass(frozen=True)
class Capabilities:
    """What a backbone can do.

    Attributes:
        pose_mode: ``"relative_continuous"`` (any delta per call: Zero123, Stable Zero123, the
            oracle), ``"fixed_view_set"`` (a published list of target poses: Zero123++, SyncDreamer,
            Wonder3D) or ``"orbit_sequence"`` (a fixed-length orbit of per-frame poses: SV3D).
        pose_signature: ``"relative"`` or ``"relative+condition_elevation"`` (Stable Zero123).
        joint_views: how many views one call denoises jointly (1 for single-view models).
        prediction_type: ``"epsilon"``, ``"v_prediction"`` or ``"edm_v"``; ``predict_noise`` always
            returns epsilon.
        differentiable_pose: gradients of ``predict_noise`` reach the camera delta.
        image_size: side of the model's square input images.
        latent_shape: ``(C, h, w)`` of ``x0``.
        license: licence of the weights, shown in results.
        test_only: the backbone uses knowledge a real model cannot have (the oracle).
    """

    latent_shape: tuple[int, int, int]
    image_size: int = 256
    pose_mode: Literal["relative_continuous", "fixed_view_set", "orbit_sequence"] = "relative_continuous"
    pose_signature: Literal["relative", "relative+condition_elevation"] = "relative"
    joint_views: int = 1
    prediction_type: Literal["epsilon", "v_prediction", "edm_v"] = "epsilon"
    differentiable_pose: bool = True
    license: str = "unknown"
    test_only: bool = False

    @property
    def scores_arbitrary_pose(self) -> bool:
        """Whether the SDS-style scores can query this backbone at any candidate viewpoint."""
        return self.pose_mode == "relative_continuous" and self.joint_views == 1


@dataclasses.dataclass
class Condition:
    """Encoded condition images: a dict of batch-first tensors, opaque to scores.

    Scores only gather rows (:meth:`select`), move it and save it; what the tensors mean is the
    backbone's business (e.g. ``clip`` (B, 1, 768) and ``concat`` (B, 4, 32, 32) for Zero123).
    """

    tensors: dict[str, torch.Tensor]

    def __post_init__(self) -> None:
        sizes = {k: v.shape[0] for k, v in self.tensors.items()}
        if len(set(sizes.values())) > 1:
            raise ValueError(f"condition tensors disagree on the batch size: {sizes}")

    def __len__(self) -> int:
        return next(iter(self.tensors.values())).shape[0] if self.tensors else 0

    def __getitem__(self, key: str) -> torch.Tensor:
        return self.tensors[key]

    def select(self, index: torch.Tensor) -> Condition:
        """Rows ``index`` (an int64 tensor) of every tensor."""
        return Condition({k: v.index_select(0, index.to(v.device)) for k, v in self.tensors.items()})

    def to(self, device: torch.device | str) -> Condition:
        """A copy on ``device`` (dtypes kept)."""
        return Condition({k: v.to(device) for k, v in self.tensors.items()})

    def state_tensors(self, prefix: str) -> dict[str, torch.Tensor]:
        """Tensors keyed ``prefix + name`` for a safetensors file."""
        return {prefix + k: v.detach().contiguous() for k, v in self.tensors.items()}

    @classmethod
    def from_state(cls, tensors: Mapping[str, torch.Tensor], prefix: str) -> Condition:
        """Inverse of :meth:`state_tensors`."""
        return cls({k[len(prefix) :]: v for k, v in tensors.items() if k.startswith(prefix)})

    @staticmethod
    def cat(conditions: Sequence[Condition]) -> Condition:
        """Concatenate conditions along the batch."""
        keys = conditions[0].tensors.keys()
        return Condition({k: torch.cat([c.tensors[k] for c in conditions], 0) for k in keys})


@dataclasses.dataclass
class GeneratedViews:
    """Output of :meth:`NovelViewBackbone.generate`.

    Attributes:
        images: ``(B, 3, S, S)`` float32 in [0, 1] on white, on the CPU.
        meta: one JSON-serialisable dict per image (e.g. the oracle's true viewpoint), or empty dicts.
    """

    images: torch.Tensor
    meta: list[dict]


class NovelViewBackbone(torch.nn.Module, ABC):
    """Interface of a novel-view diffusion model usable by gen2sm's scores.

    Subclasses set :attr:`capabilities` and implement the abstract methods. See the module
    docstring for the conventions (radians, deltas condition → target, float32 outputs).
    """

    capabilities: Capabilities

    # -- identity ----------------------------------------------------------------------------------
    def identity(self) -> dict[str, Any]:
        """JSON-serialisable description used to refuse mixing states made by another backbone."""
        return {"class": f"{type(self).__module__}.{type(self).__qualname__}"}

    @property
    def device(self) -> torch.device:
        """Device of the model's parameters and buffers."""
        for t in self._tensors():
            return t.device
        return torch.device("cpu")

    @property
    def dtype(self) -> torch.dtype:
        """Compute dtype of the model (score arithmetic stays float32 regardless)."""
        for t in self._tensors():
            if t.is_floating_point():
                return t.dtype
        return torch.float32

    def _tensors(self) -> Iterator[torch.Tensor]:
        yield from self.parameters()
        yield from self.buffers()

    # -- diffusion ---------------------------------------------------------------------------------
    @property
    @abstractmethod
    def alphas_cumprod(self) -> torch.Tensor:
        """``(T,)`` float64 cumulative alphas of the training noise schedule."""

    def add_noise(self, x0: torch.Tensor, noise: torch.Tensor, t: torch.Tensor) -> torch.Tensor:
        """Forward process at integer timesteps ``t`` ``(B,)``; float32."""
        from gen2sm.diffusion import add_noise

        return add_noise(x0, noise, t, self.alphas_cumprod)

    @abstractmethod
    def encode(self, images: torch.Tensor, meta: Sequence[Mapping[str, Any]] | None = None) -> Condition:
        """Encode condition images ``(B, 3, H, W)`` in [0, 1] into a :class:`Condition`.

        ``meta`` carries one metadata dict per image (``View.meta``); real models ignore it.
        """

    @abstractmethod
    def encode_target(
        self,
        images: torch.Tensor,
        generator: torch.Generator | None = None,
        meta: Sequence[Mapping[str, Any]] | None = None,
    ) -> torch.Tensor:
        """Clean target latents ``x0`` ``(B, *latent_shape)`` float32 of images ``(B, 3, H, W)``."""

    @abstractmethod
    def predict_noise(
        self,
        x_t: torch.Tensor,
        t: torch.Tensor,
        cond: Condition,
        d_elevation: torch.Tensor,
        d_azimuth: torch.Tensor,
        d_radius: torch.Tensor,
        cond_elevation: torch.Tensor | None = None,
    ) -> torch.Tensor:
        """Predicted noise ``(B, *latent_shape)`` float32.

        Args:
            x_t: noisy target latents ``(B, *latent_shape)``.
            t: int64 timesteps ``(B,)``.
            cond: condition of each row (``len(cond) == B``).
            d_elevation, d_azimuth, d_radius: camera delta condition → target, ``(B,)``, radians.
            cond_elevation: absolute elevation of each condition view ``(B,)``, radians.

        Must stay differentiable in the deltas (never wrap in ``no_grad``).
        """

    @abstractmethod
    def generate(
        self,
        cond: Condition,
        d_elevation: torch.Tensor,
        d_azimuth: torch.Tensor,
        d_radius: torch.Tensor,
        *,
        cond_elevation: torch.Tensor | None = None,
        steps: int = 50,
        guidance: float = 3.0,
        eta: float = 1.0,
        generator: torch.Generator | None = None,
        batch_size: int = 32,
        progress: bool = False,
        initial_noise: torch.Tensor | None = None,
    ) -> GeneratedViews:
        """Generate one novel view per row of ``cond`` at the given deltas (radians).

        ``initial_noise`` ``(B, *latent_shape)``, if given, is the sampler's starting noise (with
        ``eta = 0`` the result is then a deterministic function of it: common random numbers across
        candidates); otherwise it is drawn from ``generator``. Backbones without a sampler ignore it.
        """

    def generate_at(
        self,
        cond: Condition,
        cond_elevation: float,
        elevation: Any,
        azimuth: Any,
        *,
        cond_azimuth: float = 0.0,
        d_radius: Any = None,
        **kwargs: Any,
    ) -> GeneratedViews:
        """Generate the condition view seen from absolute viewpoints (degrees): :meth:`generate` at their deltas.

        Args:
            cond: the condition of one image (repeated for every viewpoint) or of one per viewpoint.
            cond_elevation: the condition view's elevation, degrees.
            elevation: target elevations, degrees, ``(K,)``.
            azimuth: target azimuths, degrees, ``(K,)``, in the frame where the condition view is at
                ``cond_azimuth`` (0: azimuths relative to the condition view).
            cond_azimuth: the condition view's azimuth in that frame, degrees.
            d_radius: target minus condition camera distance ``(K,)`` (default 0).
            **kwargs: the keyword arguments of :meth:`generate` (``steps``, ``guidance``, ``generator``, ...).

        Returns:
            :meth:`generate`'s :class:`GeneratedViews`, one per viewpoint.
        """
        el = torch.as_tensor(elevation, dtype=torch.float64).reshape(-1)
        az = torch.as_tensor(azimuth, dtype=torch.float64).reshape(-1)
        if el.shape != az.shape or el.numel() == 0:
            raise ValueError(f"elevation and azimuth must be non-empty and of the same length, got {el.numel()} and {az.numel()}")
        k, dev = el.numel(), self.device
        if len(cond) == 1 and k != 1:
            cond = cond.select(torch.zeros(k, dtype=torch.int64))
        elif len(cond) != k:
            raise ValueError(f"cond holds {len(cond)} conditions for {k} viewpoints; give one, or one per viewpoint")
        dr = torch.zeros(k, device=dev) if d_radius is None else torch.as_tensor(d_radius).reshape(-1).float().to(dev)
        return self.generate(
            cond,
            torch.deg2rad(el - float(cond_elevation)).float().to(dev),
            torch.deg2rad(az - float(cond_azimuth)).float().to(dev),
            dr,
            cond_elevation=torch.full((k,), float(torch.deg2rad(torch.tensor(float(cond_elevation)))), device=dev),
            **kwargs,
        )
