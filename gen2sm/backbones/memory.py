r"""Rows per model call that fit a memory budget, from a **measured** per-row memory estimate.

:func:`rows_for_budget` answers "how many denoiser rows can one ``predict_noise`` call take within
``max_memory_gb``?", for calls without gradients (search: the scores' ``chunk_rows``) or with them
(refinement: ``grad_chunk_rows``, whose activations live until the backward pass). It reads
:func:`row_memory`, which runs the backbone's own ``predict_noise`` — with its dtype, savings and
gradient checkpointing — at batch 1 and 2 and fits the memory of a call as

.. math::  \mathrm{bytes}(B) = \mathrm{weights} + \mathrm{fixed} + B\cdot\mathrm{per\_row},
           \qquad \mathrm{per\_row} = m(2) - m(1),\ \mathrm{fixed} = m(1) - \mathrm{per\_row}

where :math:`m(B)` is the **peak memory above the weights** of one call of ``B`` rows (for
``grad=True``: the forward, the row loss and the backward to the camera deltas, as the engine runs
them):

* on CUDA, from the allocator (``torch.cuda.max_memory_allocated`` above what was allocated before);
* elsewhere, by counting the live tensor storages: a ``TorchDispatchMode`` sees every tensor an
  operator allocates, including the backward pass, and a weak reference tells when its storage is
  freed; the peak of their sum is :math:`m(B)`. It misses what kernels allocate internally
  (workspaces) and the allocator's fragmentation: an approximation from below, by the size of the
  largest such workspace.

For ``grad=True`` the bytes saved for backward are reported too (``saved_per_row_bytes``, measured
with ``torch.autograd.graph.saved_tensors_hooks``, each storage counted once, weights excluded): the
part of a row's memory that lives until the backward pass. Under gradient checkpointing the tensors
saved inside checkpointed blocks are recomputed in the backward, and the measured peak includes that.

The estimate is measured once per architecture (the UNet config, or the backbone class), dtype,
device type, savings and checkpointing, and cached (:func:`clear_cache`). Asked for another
``dtype`` than the backbone's, it scales the measured bytes by the ratio of element sizes (a
documented approximation: a few float32 tensors — the timestep embedding's input, the returned
noise — do not scale). Budgets are in GB = 10⁹ bytes.
"""

from __future__ import annotations

import dataclasses
import json
import math

import torch
from torch.multiprocessing.reductions import StorageWeakRef
from torch.utils._python_dispatch import TorchDispatchMode
from torch.utils._pytree import tree_flatten

from gen2sm.backbones.base import NovelViewBackbone, resolve_dtype

__all__ = ["RowMemory", "row_memory", "rows_for_budget", "clear_cache", "GB"]

#: bytes in one GB of a budget
GB = 1e9

_CACHE: dict[tuple, RowMemory] = {}


@dataclasses.dataclass(frozen=True)
class RowMemory:
    """Measured memory of a model call, in bytes: ``weight_bytes + fixed_bytes + rows * per_row_bytes``.

    Attributes:
        dtype: the dtype the figures are for.
        grad: with gradients (forward, loss and backward) or without.
        weight_bytes: the backbone's parameters and buffers.
        fixed_bytes: batch-independent working memory of a call, beyond the weights (``>= 0``).
        per_row_bytes: working memory of each row of a call.
        saved_per_row_bytes: bytes saved for backward per row (``grad`` only, else ``None``).
        method: ``"cuda allocator"`` or ``"live tensors"`` (module docstring).
        measured_dtype: the backbone dtype the figures were measured in (scaled to ``dtype``).
    """

    dtype: str
    grad: bool
    weight_bytes: int
    fixed_bytes: int
    per_row_bytes: int
    saved_per_row_bytes: int | None
    method: str
    measured_dtype: str

    def bytes_for(self, rows: int) -> int:
        """Estimated peak bytes of a call of ``rows`` rows, weights included."""
        return self.weight_bytes + self.fixed_bytes + int(rows) * self.per_row_bytes

    def rows_within(self, budget_bytes: float) -> int:
        """The largest number of rows whose :meth:`bytes_for` fits ``budget_bytes`` (may be 0)."""
        return max(0, math.floor((budget_bytes - self.weight_bytes - self.fixed_bytes) / self.per_row_bytes))


class _LiveBytes(TorchDispatchMode):
    """Peak bytes of the tensor storages allocated by operators while active (module docstring)."""

    def __init__(self) -> None:
        super().__init__()
        self.live: dict[int, tuple[StorageWeakRef, int]] = {}
        self.current = 0
        self.peak = 0

    def _sweep(self) -> None:
        dead = [p for p, (ref, _) in self.live.items() if ref.expired()]
        for p in dead:
            self.current -= self.live.pop(p)[1]

    def __torch_dispatch__(self, func, types, args=(), kwargs=None):
        out = func(*args, **(kwargs or {}))
        inputs = {t.untyped_storage().data_ptr() for t in tree_flatten((args, kwargs))[0] if isinstance(t, torch.Tensor)}
        for t in tree_flatten(out)[0]:
            if not isinstance(t, torch.Tensor):
                continue
            st = t.untyped_storage()
            ptr = st.data_ptr()
            if ptr == 0 or ptr in inputs:  # empty, a view of an input or in place
                continue
            if ptr in self.live:
                if not self.live[ptr][0].expired():
                    continue  # the same storage again
                self.current -= self.live.pop(ptr)[1]
            n = int(st.nbytes())
            if self.current + n > self.peak:
                self._sweep()  # only a would-be new peak needs the exact current sum
            self.live[ptr] = (StorageWeakRef(st), n)
            self.current += n
            self.peak = max(self.peak, self.current)
        return out


def _weight_bytes(backbone: torch.nn.Module, scale: float) -> int:
    total = 0
    for t in list(backbone.parameters()) + list(backbone.buffers()):
        total += t.numel() * t.element_size() * (scale if t.is_floating_point() and t.dtype != torch.float64 else 1.0)
    return int(total)


def _inputs(backbone: NovelViewBackbone, rows: int, grad: bool, seed: int = 0) -> tuple:
    """Rows of a worst-case call: distinct noisy targets (nothing shared), one encoded white image."""
    g = torch.Generator().manual_seed(seed)
    size = backbone.capabilities.image_size
    with torch.no_grad():
        cond = backbone.encode(torch.ones(1, 3, size, size)).select(torch.zeros(rows, dtype=torch.int64))
    x_t = torch.randn(rows, *backbone.capabilities.latent_shape, generator=g).to(backbone.device)
    t = torch.full((rows,), 500, dtype=torch.int64, device=backbone.device)
    deltas = [torch.linspace(0.1, 0.5, rows, device=backbone.device) for _ in range(3)]
    if grad:
        deltas = [d.requires_grad_(True) for d in deltas]
    return x_t, t, cond, deltas


def _call(backbone: NovelViewBackbone, x_t, t, cond, deltas, grad: bool) -> None:
    """One ``predict_noise`` call as the engine makes it (with ``grad``: the row loss and its backward)."""
    with torch.set_grad_enabled(grad):
        pred = backbone.predict_noise(x_t, t, cond, *deltas)
        if grad:
            loss = (pred.float() - x_t.float()).pow(2).flatten(1).mean(1).sum()
            torch.autograd.grad(loss, deltas, allow_unused=True)


def _peak(backbone: NovelViewBackbone, rows: int, grad: bool) -> tuple[int, int | None, str]:
    """Peak bytes above the weights of a call of ``rows`` rows, bytes saved for backward, method."""
    x_t, t, cond, deltas = _inputs(backbone, rows, grad)
    weights = {p.untyped_storage().data_ptr() for p in list(backbone.parameters()) + list(backbone.buffers())}
    saved: dict[int, int] = {}

    def pack(x: torch.Tensor) -> torch.Tensor:
        st = x.untyped_storage()
        if st.data_ptr() not in weights:
            saved[st.data_ptr()] = int(st.nbytes())
        return x

    hooks = torch.autograd.graph.saved_tensors_hooks(pack, lambda x: x)
    if backbone.device.type == "cuda":
        torch.cuda.synchronize(backbone.device)
        base = torch.cuda.memory_allocated(backbone.device)
        torch.cuda.reset_peak_memory_stats(backbone.device)
        with hooks:
            _call(backbone, x_t, t, cond, deltas, grad)
        torch.cuda.synchronize(backbone.device)
        return int(torch.cuda.max_memory_allocated(backbone.device) - base), (sum(saved.values()) if grad else None), "cuda allocator"
    with hooks, _LiveBytes() as live:
        _call(backbone, x_t, t, cond, deltas, grad)
    return int(live.peak), (sum(saved.values()) if grad else None), "live tensors"


def _key(backbone: NovelViewBackbone, grad: bool) -> tuple:
    unet = getattr(backbone, "unet", None)
    arch = json.dumps(dict(unet.config), sort_keys=True, default=str) if unet is not None and hasattr(unet, "config") else ""
    savings = backbone.savings() if hasattr(backbone, "savings") else {}
    ckpt = bool(getattr(unet, "is_gradient_checkpointing", False)) if unet is not None else False
    return (type(backbone).__qualname__, arch, tuple(backbone.capabilities.latent_shape), str(backbone.dtype),
            backbone.device.type, tuple(sorted(savings.items())), ckpt, bool(grad))


def clear_cache() -> None:
    """Forget every measured estimate (:func:`row_memory` measures again)."""
    _CACHE.clear()


def row_memory(backbone: NovelViewBackbone, grad: bool, dtype: torch.dtype | str | None = None) -> RowMemory:
    """The measured memory model of one ``predict_noise`` call (module docstring); cached.

    Args:
        backbone: the model, as it will run (device, dtype, savings, gradient checkpointing). Its
            ``encode`` must accept plain images (every real backbone does; the oracle does not).
        grad: with gradients to the camera deltas (refinement) or without (search).
        dtype: the dtype to estimate for (default: the backbone's); another dtype scales the
            measurement by the ratio of element sizes.

    Returns:
        :class:`RowMemory` for ``dtype``.
    """
    target = backbone.dtype if dtype is None else resolve_dtype(dtype)
    key = _key(backbone, grad)
    if key not in _CACHE:
        compiled = getattr(backbone, "_compile_opts", None) is not None
        if compiled:  # measure the eager forward: a compiled graph hides its operators
            original = backbone.unet_options["compile"]
            backbone.configure(compile=False)
        try:
            with torch.inference_mode(False):  # callable from inside inference or no-grad code
                m1, s1, method = _peak(backbone, 1, grad)
                m2, s2, _ = _peak(backbone, 2, grad)
        finally:
            if compiled:
                backbone.configure(compile=original)
        per_row = max(m2 - m1, 1)
        saved = None if s1 is None or s2 is None else max(s2 - s1, 0)
        _CACHE[key] = RowMemory(
            dtype=str(backbone.dtype).replace("torch.", ""), grad=bool(grad), weight_bytes=_weight_bytes(backbone, 1.0),
            fixed_bytes=max(m1 - per_row, 0), per_row_bytes=per_row, saved_per_row_bytes=saved, method=method,
            measured_dtype=str(backbone.dtype).replace("torch.", ""),
        )
    base = _CACHE[key]
    measured = backbone.dtype
    if target == measured:
        return base
    scale = torch.empty((), dtype=target).element_size() / torch.empty((), dtype=measured).element_size()
    return dataclasses.replace(
        base, dtype=str(target).replace("torch.", ""), weight_bytes=_weight_bytes(backbone, scale),
        fixed_bytes=int(base.fixed_bytes * scale), per_row_bytes=max(int(base.per_row_bytes * scale), 1),
        saved_per_row_bytes=None if base.saved_per_row_bytes is None else int(base.saved_per_row_bytes * scale),
    )


def rows_for_budget(
    backbone: NovelViewBackbone, max_memory_gb: float, grad: bool, *, dtype: torch.dtype | str | None = None
) -> int:
    """The largest number of rows per model call whose estimated peak memory fits ``max_memory_gb``.

    Args:
        backbone: the model as it will run (:func:`row_memory`).
        max_memory_gb: the budget in GB (10⁹ bytes), weights included.
        grad: rows with gradients (refinement: the scores' ``grad_chunk_rows``) or without
            (search: ``chunk_rows``).
        dtype: estimate for this dtype instead of the backbone's (scaled; :func:`row_memory`).

    Returns:
        rows ``>= 1``; monotone in the budget; with ``grad`` at most the rows without.

    Raises:
        ValueError: a budget that is not a positive number, or too small for one row (the message
            gives the minimum).
    """
    if isinstance(max_memory_gb, bool) or not isinstance(max_memory_gb, (int, float)) or not max_memory_gb > 0:
        raise ValueError(f"max_memory_gb must be a positive number of GB, got {max_memory_gb!r}")
    mem = row_memory(backbone, grad, dtype)
    rows = mem.rows_within(float(max_memory_gb) * GB)
    if rows < 1:
        need = mem.bytes_for(1) / GB
        raise ValueError(
            f"max_memory_gb={max_memory_gb} is too small for one {'gradient ' if grad else ''}row of this model in {mem.dtype}: "
            f"it needs at least {need:.3g} GB (weights {mem.weight_bytes / GB:.3g} GB + call {mem.fixed_bytes / GB:.3g} GB "
            f"+ {mem.per_row_bytes / GB:.3g} GB per row); raise max_memory_gb, use a smaller dtype or gradient checkpointing"
        )
    return rows
