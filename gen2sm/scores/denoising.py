"""The batched denoiser-residual engine shared by the two-side and one-side scores.

* :class:`RowBlock` — one family of denoiser **rows**: each row is one noisy target through the
  model, conditioned on one condition at one camera delta, scoring one candidate.
* :class:`DenoiserObjective` — an objective that is a weighted sum of per-row noise-prediction
  residuals. Every candidate expands into rows; all rows of all candidates are gathered, chunked
  into batches of at most ``chunk_rows`` and sent through ``backbone.predict_noise`` — never one
  call per candidate. Noise and timesteps are fixed per objective and shared by all candidates,
  terms and directions (**common random numbers**), so score differences come from the candidate
  alone. ``value_and_grad`` back-propagates chunk by chunk (``grad_chunk_rows``), so memory stays
  bounded; ``rows`` counts the rows spent; stages (search / refine) share encodings and draw their
  own fixed noise.
* :class:`DenoisingScore` — the settings of these scores (M samples per stage, the timestep range,
  chunk sizes) and the helpers that draw their fixed samples and encode in chunks.
"""

from __future__ import annotations

import dataclasses
from abc import abstractmethod
from collections.abc import Callable, Mapping, Sequence
from typing import Any

import torch

from gen2sm._checks import check_positive_int
from gen2sm.backbones.base import Condition, NovelViewBackbone
from gen2sm.diffusion import stratified_timesteps
from gen2sm.scores.base import BackboneScore, Objective, Terms

__all__ = ["WEIGHTINGS", "DenoiserObjective", "DenoisingScore", "RowBlock", "mse_row_loss"]

#: how the rows of the denoising scores are weighted (:class:`DenoisingScore`)
WEIGHTINGS = ("eps", "x0")


@dataclasses.dataclass
class RowBlock:
    """One family of denoiser rows: ``target[target_index]`` noised with ``noise[sample]`` at
    ``timesteps[sample]``, conditioned on ``cond[cond_index]`` with camera deltas ``pose(rows)``.

    Attributes:
        candidate: ``(R,)`` int64, the candidate each row scores.
        target: ``(Bt, *latent)`` float32 clean target latents.
        target_index: ``(R,)`` int64 into ``target``.
        cond: condition with ``Bc`` entries.
        cond_index: ``(R,)`` int64 into ``cond``.
        sample: ``(R,)`` int64 index of the (noise, timestep) sample.
        pose: maps row indices ``(r,)`` to ``(d_elevation, d_azimuth, d_radius, cond_elevation)``,
            radians, each ``(r,)``; computed per chunk so gradients stay per chunk.
        weight: factor on each row's loss (``1/M`` averages over the samples).
    """

    candidate: torch.Tensor
    target: torch.Tensor
    target_index: torch.Tensor
    cond: Condition
    cond_index: torch.Tensor
    sample: torch.Tensor
    pose: Callable[[torch.Tensor], tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor | None]]
    weight: float = 1.0

    def __len__(self) -> int:
        return int(self.candidate.numel())


def mse_row_loss(residual: torch.Tensor) -> torch.Tensor:
    """Mean squared residual of each row: ``(B, ...) -> (B,)``, float32."""
    return residual.float().pow(2).flatten(1).mean(1)


class DenoiserObjective(Objective):
    """Engine for objectives that are weighted sums of per-row noise-prediction residuals.

    Subclasses implement :meth:`blocks`. Each row's loss is ``row_loss(eps_hat - eps)`` (mean squared
    residual by default) in float32; a candidate's loss is the weighted sum over its rows.

    Args:
        backbone: the denoiser.
        noise: ``(M, *latent)`` float32 noise samples, shared by all candidates and terms.
        timesteps: ``(M,)`` int64 timesteps, one per sample.
        chunk_rows: maximum rows per ``predict_noise`` call without gradients.
        row_loss: reduction of a residual ``(B, *latent)`` to ``(B,)``.
        n_terms: number of terms of the sum.
        grad_chunk_rows: maximum rows per call in :meth:`value_and_grad`, whose activations are
            kept for the backward pass (:func:`gen2sm.backbones.memory.row_memory` measures a row's).
        sample_weight: optional ``(M,)`` factor on the rows of each (noise, timestep) sample, e.g.
            the x₀-space weighting of :meth:`DenoisingScore.sample_weights` (``None``: 1).
        pack_blocks: fill every model call with rows of consecutive blocks (e.g. both directions of
            the two-side score in one call) instead of chunking each block on its own; equal to the
            unpacked computation within float rounding of a different batch, and fewer, fuller calls
            (what a GPU at small batches pays for). ``False`` keeps one block per call.
    """

    def __init__(
        self,
        backbone: NovelViewBackbone,
        noise: torch.Tensor,
        timesteps: torch.Tensor,
        chunk_rows: int,
        row_loss: Callable[[torch.Tensor], torch.Tensor] = mse_row_loss,
        n_terms: int = 1,
        grad_chunk_rows: int | None = None,
        sample_weight: torch.Tensor | None = None,
        pack_blocks: bool = False,
    ) -> None:
        check_positive_int(chunk_rows, "chunk_rows")
        if sample_weight is not None and tuple(sample_weight.shape) != (int(noise.shape[0]),):
            raise ValueError(f"sample_weight must have one value per sample, shape ({noise.shape[0]},), got {tuple(sample_weight.shape)}")
        if grad_chunk_rows is not None:
            check_positive_int(grad_chunk_rows, "grad_chunk_rows")
        self.backbone = backbone
        self.noise = noise
        self.timesteps = timesteps
        self.chunk_rows = int(chunk_rows)
        self.grad_chunk_rows = int(grad_chunk_rows or chunk_rows)
        self.row_loss = row_loss
        self.sample_weight = None if sample_weight is None else sample_weight.detach().double().cpu()
        self.n_terms = int(n_terms)
        self.pack_blocks = bool(pack_blocks)
        self.rows = 0
        self.purpose = "search"
        self._stages: dict[str, DenoiserObjective] = {}

    def _join_stages(self, purpose: str, stages: dict[str, DenoiserObjective] | None = None) -> None:
        """Register this objective as the ``purpose`` stage of a family sharing encodings."""
        self.purpose = purpose
        self._stages = {} if stages is None else stages
        self._stages[purpose] = self

    def _new_stage(self, purpose: str) -> DenoiserObjective:
        """A sibling objective for another stage; subclasses that support stages override this."""
        raise ValueError(f"{type(self).__name__} has no {purpose!r} stage")

    def stage(self, purpose: str) -> DenoiserObjective:
        if purpose not in self._stages:
            self._new_stage(purpose)._join_stages(purpose, self._stages)
        return self._stages[purpose]

    @property
    def rows_all_stages(self) -> int:
        """Rows spent by this objective and its sibling stages together."""
        return sum(s.rows for s in self._stages.values()) if self._stages else self.rows

    @property
    def n_samples(self) -> int:
        """Number M of (noise, timestep) samples."""
        return int(self.noise.shape[0])

    @abstractmethod
    def blocks(
        self, elevation: torch.Tensor, azimuth: torch.Tensor, d_radius: torch.Tensor, terms: torch.Tensor
    ) -> list[RowBlock]:
        """The row blocks for candidates (degrees, ``(K,)`` float64) and term indices ``(T,)``."""

    # -- public API --------------------------------------------------------------------------------
    def __call__(self, elevation: Any, azimuth: Any, d_radius: Any = None, terms: Terms = None) -> torch.Tensor:
        el, az, dr, term_idx = self._inputs(elevation, azimuth, d_radius, terms)
        need_grad = el.requires_grad or az.requires_grad or dr.requires_grad
        with torch.set_grad_enabled(need_grad and torch.is_grad_enabled()):
            return self._evaluate(el, az, dr, term_idx, grad_inputs=None)[0]

    def value_and_grad(
        self, elevation: Any, azimuth: Any, d_radius: Any = None, terms: Terms = None
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
        el, az, dr, term_idx = self._inputs(elevation, azimuth, d_radius, terms)
        el, az, dr = (x.detach().clone().requires_grad_(True) for x in (el, az, dr))
        with torch.enable_grad():
            loss, grads = self._evaluate(el, az, dr, term_idx, grad_inputs=[el, az, dr])
        assert grads is not None
        return loss, grads[0], grads[1], grads[2]

    # -- internals ---------------------------------------------------------------------------------
    def _inputs(
        self, elevation: Any, azimuth: Any, d_radius: Any, terms: Terms
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
        el, az, dr = self.candidates(elevation, azimuth, d_radius)
        return el, az, dr, self._terms(terms)

    def _terms(self, terms: Terms) -> torch.Tensor:
        if terms is None:
            return torch.arange(self.n_terms)
        if isinstance(terms, slice):
            return torch.arange(self.n_terms)[terms]
        idx = torch.as_tensor(terms, dtype=torch.int64).reshape(-1)
        if idx.numel() == 0:
            raise ValueError("terms is empty; pass None to use all terms")
        if int(idx.min()) < 0 or int(idx.max()) >= self.n_terms:
            raise ValueError(f"terms must be indices in [0, {self.n_terms}), got {idx.tolist()}")
        return idx

    def _evaluate(
        self,
        el: torch.Tensor,
        az: torch.Tensor,
        dr: torch.Tensor,
        terms: torch.Tensor,
        grad_inputs: list[torch.Tensor] | None,
    ) -> tuple[torch.Tensor, list[torch.Tensor] | None]:
        K = el.numel()
        device = self.noise.device
        loss = torch.zeros(K, dtype=torch.float64)
        grads = [torch.zeros_like(x) for x in grad_inputs] if grad_inputs is not None else None
        step = self.grad_chunk_rows if grad_inputs is not None else self.chunk_rows
        for parts in self._calls(self.blocks(el, az, dr, terms), step):
            contrib = self._chunk(parts, device, K)
            if grad_inputs is not None:
                g = torch.autograd.grad(contrib.sum(), grad_inputs, allow_unused=True)
                for acc, gi in zip(grads, g):  # type: ignore[arg-type]
                    if gi is not None:
                        acc += gi
                loss += contrib.detach()
            else:
                loss = loss + contrib
        return loss, grads

    def _calls(self, blocks: list[RowBlock], step: int) -> list[list[tuple[RowBlock, torch.Tensor]]]:
        """The model calls: each a list of ``(block, rows)`` parts of at most ``step`` rows in all —
        one block per call, or (:attr:`pack_blocks`) consecutive blocks' rows filling every call."""
        calls: list[list[tuple[RowBlock, torch.Tensor]]] = []
        if not self.pack_blocks:
            for block in blocks:
                for start in range(0, len(block), step):
                    calls.append([(block, torch.arange(start, min(start + step, len(block))))])
            return calls
        current: list[tuple[RowBlock, torch.Tensor]] = []
        room = step
        for block in blocks:
            start = 0
            while start < len(block):
                n = min(room, len(block) - start)
                current.append((block, torch.arange(start, start + n)))
                start, room = start + n, room - n
                if room == 0:
                    calls.append(current)
                    current, room = [], step
        if current:
            calls.append(current)
        return calls

    def _inputs_of(self, block: RowBlock, rows: torch.Tensor, device: torch.device) -> tuple[Any, ...]:
        """The model inputs of ``rows`` of ``block``: ``(x_t, t, eps, cond, d_el, d_az, d_r, c_el)``."""
        sample = block.sample[rows].to(device)
        eps = self.noise.index_select(0, sample)
        t = self.timesteps.to(device).index_select(0, sample)
        x0 = block.target.index_select(0, block.target_index[rows].to(block.target.device))
        x_t = self.backbone.add_noise(x0, eps, t)
        cond = block.cond.select(block.cond_index[rows])
        d_el, d_az, d_r, c_el = block.pose(rows)
        return x_t, t, eps, cond, d_el, d_az, d_r, c_el

    def _chunk(self, parts: list[tuple[RowBlock, torch.Tensor]], device: torch.device, K: int) -> torch.Tensor:
        inputs = [self._inputs_of(block, rows, device) for block, rows in parts]
        if len({c_el is None for *_, c_el in inputs}) > 1:  # blocks with and without a condition elevation: apart
            return sum((self._chunk([p], device, K) for p in parts), torch.zeros(K, dtype=torch.float64))
        if len(inputs) == 1:
            x_t, t, eps, cond, d_el, d_az, d_r, c_el = inputs[0]
        else:
            x_t, t, eps = (torch.cat([x[i] for x in inputs], 0) for i in range(3))
            cond = Condition.cat([x[3] for x in inputs])
            d_el, d_az, d_r = (torch.cat([x[i] for x in inputs], 0) for i in range(4, 7))
            c_el = None if inputs[0][7] is None else torch.cat([x[7] for x in inputs], 0)
        cast = dict(device=device, dtype=torch.float32)
        pred = self.backbone.predict_noise(
            x_t,
            t,
            cond,
            d_el.to(**cast),
            d_az.to(**cast),
            d_r.to(**cast),
            None if c_el is None else c_el.to(**cast),
        )
        per_row_all = self.row_loss(pred.float() - eps.float()).double().cpu()
        out = torch.zeros(K, dtype=torch.float64)
        offset = 0
        for block, rows in parts:
            per_row = per_row_all[offset : offset + rows.numel()]
            offset += rows.numel()
            if self.sample_weight is not None:
                per_row = per_row * self.sample_weight[block.sample[rows]]
            self.rows += int(rows.numel())
            out = out.index_add(0, block.candidate[rows], per_row * block.weight)
        return out


class DenoisingScore(BackboneScore):
    """Shared settings and helpers of the denoiser-residual scores (the engine's settings).

    Args:
        n_samples: M, the (noise, timestep) samples per term in search stages.
        n_samples_refine: M in refine stages (a fresh, fixed noise draw; official: 2).
        timestep_range: fractions ``(lo, hi)`` of the schedule for the stratified timesteps.
        chunk_rows: maximum denoiser rows per model call.
        grad_chunk_rows: maximum rows per model call when gradients are needed (refinement).
        reference_input: ``"generation"`` (the official 220-px thumbnail) or ``"score"``
            (the same framing as the query) for the reference image fed to the model.
        seed: seed of every random draw (noise, posterior samples, generation).
        max_memory_gb: a memory budget in GB (weights included) from which the rows per model call
            are chosen for the backbone as it runs (:func:`gen2sm.backbones.memory.rows_for_budget`,
            measured once per architecture and dtype): then ``chunk_rows`` and ``grad_chunk_rows``
            are upper limits (``None``: they are used as given). E.g. 24 for a 24 GB card.
        weighting: ``"eps"`` (the paper's and the official code's: the ε-MSE of every row) or
            ``"x0"`` (each row's ε-MSE × σ²/α² = (1 − ᾱ_t)/ᾱ_t, the MSE of the implied clean target
            x̂₀): with x_t = α x₀ + σ ε an ε error δ is an x₀ error σ δ / α, so at a fixed t
            both rank candidates alike, but a sum over timesteps in ε is dominated by the low-noise
            terms, which pin x₀ down and carry little pose signal (:data:`WEIGHTINGS`).
        pack_blocks: fill each model call with the rows of consecutive row blocks — the two-side
            score's two directions in one call where they fit (:class:`DenoiserObjective`); equal to
            the unpacked calls within float rounding, fewer and fuller calls (a GPU's saving at small
            batches, e.g. a refinement's few rows; not a CPU's, where a call costs in proportion to
            its rows; ``benchmarks/unet_savings.py --pack`` measures it).
            ``False`` (the default, and the paper preset's) keeps one block per call.
    """

    def __init__(
        self,
        n_samples: int = 2,
        n_samples_refine: int = 2,
        timestep_range: Sequence[float] = (0.4, 0.43),
        chunk_rows: int = 256,
        grad_chunk_rows: int = 32,
        reference_input: str = "generation",
        seed: int = 0,
        weighting: str = "eps",
        max_memory_gb: float | None = None,
        pack_blocks: bool = False,
    ) -> None:
        super().__init__(reference_input=reference_input, seed=seed)
        if not isinstance(pack_blocks, bool):
            raise ValueError(f"pack_blocks must be True or False, got {pack_blocks!r}")
        self.pack_blocks = pack_blocks
        if max_memory_gb is not None and (isinstance(max_memory_gb, bool) or not isinstance(max_memory_gb, (int, float))
                                          or not max_memory_gb > 0):
            raise ValueError(f"max_memory_gb must be a positive number of GB or None, got {max_memory_gb!r}")
        self.max_memory_gb = None if max_memory_gb is None else float(max_memory_gb)
        if weighting not in WEIGHTINGS:
            raise ValueError(f"weighting must be one of {WEIGHTINGS}, got {weighting!r}")
        self.weighting = weighting
        self.n_samples = check_positive_int(n_samples, "n_samples", integral_floats=False)
        self.n_samples_refine = check_positive_int(n_samples_refine, "n_samples_refine", integral_floats=False)
        self.chunk_rows = check_positive_int(chunk_rows, "chunk_rows", integral_floats=False)
        self.grad_chunk_rows = check_positive_int(grad_chunk_rows, "grad_chunk_rows", integral_floats=False)
        self.timestep_range = (float(timestep_range[0]), float(timestep_range[1]))
        stratified_timesteps(1, self.timestep_range)  # validates the range

    def identity(self) -> dict:
        return {
            "n_samples": self.n_samples,
            "n_samples_refine": self.n_samples_refine,
            "timestep_range": list(self.timestep_range),
            "reference_input": self.reference_input,
            "seed": self.seed,
            **({"weighting": self.weighting} if self.weighting != "eps" else {}),
        }

    def row_loss(self, residual: torch.Tensor) -> torch.Tensor:
        """Per-row loss of a noise residual ``(B, *latent) -> (B,)``: the mean squared residual.

        Override in a subclass for a robust or weighted variant (see ``examples/``).
        """
        return mse_row_loss(residual)

    # -- helpers for subclasses --------------------------------------------------------------------
    def chunk_sizes(self, backbone: NovelViewBackbone) -> tuple[int, int]:
        """Rows per model call without and with gradients: ``chunk_rows`` and ``grad_chunk_rows``, each
        capped by what fits :attr:`max_memory_gb` on ``backbone`` when a budget is set.

        Raises:
            ValueError: the budget does not fit one row (the message gives the minimum).
        """
        if self.max_memory_gb is None:
            return self.chunk_rows, self.grad_chunk_rows
        from gen2sm.backbones.memory import rows_for_budget

        return (min(self.chunk_rows, rows_for_budget(backbone, self.max_memory_gb, grad=False)),
                min(self.grad_chunk_rows, rows_for_budget(backbone, self.max_memory_gb, grad=True)))

    def sample_weights(self, backbone: NovelViewBackbone, timesteps: torch.Tensor) -> torch.Tensor | None:
        """Per-sample row weights of :attr:`weighting` at ``timesteps`` ``(M,)``: ``None`` for ``"eps"``.

        Raises:
            ValueError: x₀ weighting at a timestep with ᾱ_t = 0 (zero terminal SNR), where x₀ is undefined.
        """
        if self.weighting == "eps":
            return None
        ab = backbone.alphas_cumprod.detach().double().cpu()[timesteps.cpu()]
        if bool((ab <= 0).any()):
            raise ValueError(f"x0 weighting is undefined at timesteps {timesteps.tolist()} (ᾱ_t = 0); use lower timesteps")
        return (1.0 - ab) / ab

    def samples(self, backbone: NovelViewBackbone, purpose: str) -> tuple[torch.Tensor, torch.Tensor]:
        """Fixed noise ``(M, *latent)`` float32 on the backbone's device and timesteps ``(M,)``."""
        if purpose not in ("search", "refine"):
            raise ValueError(f"purpose must be 'search' or 'refine', got {purpose!r}")
        m = self.n_samples if purpose == "search" else self.n_samples_refine
        shape = (m, *backbone.capabilities.latent_shape)
        noise = torch.randn(shape, generator=self.rng(100 if purpose == "search" else 101), dtype=torch.float32)
        return noise.to(backbone.device), stratified_timesteps(m, self.timestep_range)

    @staticmethod
    def encode_chunked(
        backbone: NovelViewBackbone, images: torch.Tensor, meta: Sequence[Mapping] | None, batch: int
    ) -> Condition:
        """``backbone.encode`` in chunks of ``batch`` images."""
        parts = [
            backbone.encode(images[i : i + batch], None if meta is None else meta[i : i + batch])
            for i in range(0, images.shape[0], batch)
        ]
        return Condition.cat(parts)

    @staticmethod
    def encode_target_chunked(
        backbone: NovelViewBackbone,
        images: torch.Tensor,
        meta: Sequence[Mapping] | None,
        batch: int,
        generator: torch.Generator,
    ) -> torch.Tensor:
        """``backbone.encode_target`` in chunks of ``batch`` images (one generator for all)."""
        parts = [
            backbone.encode_target(images[i : i + batch], generator, None if meta is None else meta[i : i + batch])
            for i in range(0, images.shape[0], batch)
        ]
        return torch.cat(parts, 0)
