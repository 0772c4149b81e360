r"""One query's candidate evaluations sharded over the ranks of a multi-process launch (the multi-GPU latency path).

A search strategy (:mod:`gen2sm.search`) evaluates its candidates through the
:class:`gen2sm.search.base.SearchObjective` protocol; :class:`ShardedObjective` wraps any such
objective so that every call is split over ``world_size`` processes (ranks) that all run the same
search on the same inputs, and gives every rank the same answer:

* **K ≥ world_size candidates** (a grid round, a CMA-ES generation): rank ``r`` evaluates the
  ``r``-th contiguous share of the candidates (shares differ by at most one candidate, the larger
  first), on every term asked for; the losses (and gradients for ``value_and_grad``) are gathered
  back into the original order. Each candidate's loss is computed entirely by one process: the same
  value as one process computes, up to the composition of the model's batches (a share's rows are
  chunked differently, and a batched float32 kernel may round a row differently in another batch).
  Requirement: a candidate's loss does not depend on the other candidates of the call (true of every
  gen2sm objective: a row scores one candidate, with noise fixed per objective).
* **K < world_size** (one trust-region or SGD candidate, the final score at the returned pose): the
  call's terms (``terms=`` indices, all ``n_terms`` for ``None``, a slice resolved against
  ``n_terms``) are split into contiguous shares instead, rank ``r`` evaluates every candidate on its
  share, and the losses and gradients are summed over the ranks. Requirement: **the loss is the sum
  of its terms' losses** over any partition of the terms (true of the denoiser objectives,
  :class:`gen2sm.scores.denoising.DenoiserObjective`, whose terms are the intermediate views;
  :class:`gen2sm.search.HalvingGridSearch` relies on it too). When the call has fewer terms than
  ranks (a one-term objective: one-side, generate-and-match) nothing is split: with
  ``few_terms="rank0"`` (the default) rank 0 evaluates the call unsharded and the others receive its
  result (the other ranks wait); ``few_terms="error"`` refuses the call with a ``ValueError``.

Every rank must make the same calls in the same order; each call's inputs travel (as a digest)
with its results, and ranks whose calls differ are refused at once with a ``ValueError`` on every
rank (rather than mixing the losses of different candidates).

**Exactness.** Every exchange is an ``all_gather`` of float64 CPU tensors (a copy of bytes, exact),
and the sums of the terms branch are done by every rank locally in rank order 0, 1, ..., so every
rank holds bit-identical losses and gradients and takes the same search decisions. The sharded
losses are not bit-identical to one process's: they differ by the batch composition above and, in
the terms branch, by the order of the float64 sum over the terms (``tests/core/test_sharding.py``
bounds the difference on the tiny random Zero123: losses within 1e-6 relative, gradients within
1e-5 of their largest component — the float32 backward rounds more).

**Rows.** :attr:`ShardedObjective.rows` counts the denoiser rows spent by all ranks together (each
call's per-rank increments are gathered with its losses), so the rows of a query are those of one
process; the rank-0 fallback counts its rows once.

**Communication** goes through a :class:`Communicator` (``rank``, ``world_size`` and
``all_gather``). :func:`as_communicator` makes one of a launched Lightning Fabric:
:class:`TorchDistributedCommunicator` calls ``torch.distributed.all_gather`` directly on the
process group Fabric set up when it is gloo (CPU processes), else on a gloo group created next to it
(``new_group(backend="gloo")``, e.g. beside NCCL), so the reductions stay float64 on the CPU and
nothing is moved to a GPU for them. (Fabric's own ``fabric.all_gather``/``all_reduce`` use the world
group, which under NCCL takes CUDA tensors only, and put a barrier before every reduction.) A world
of size 1 is a transparent pass-through: no collective, the wrapped objective's own values and rows.

Nothing is moved between devices: the candidates are handed to the wrapped objective as given (CPU
float64, as every strategy passes them), and its losses must be CPU tensors (float32 ones are
widened to float64 exactly); a loss on a GPU is refused with a ``ValueError``.
"""

from __future__ import annotations

import hashlib
from collections.abc import Mapping
from typing import Any, Protocol, runtime_checkable

import torch

from gen2sm.scores.base import Objective
from gen2sm.search.base import CallableObjective, SearchObjective, Terms, as_search_objective

__all__ = [
    "FEW_TERMS", "Communicator", "ShardedObjective", "SingleProcess", "TorchDistributedCommunicator", "as_communicator",
    "check_same_on_all_ranks", "shares",
]

#: what :class:`ShardedObjective` does with a call of fewer candidates and fewer terms than ranks
FEW_TERMS = ("rank0", "error")


@runtime_checkable
class Communicator(Protocol):
    """What :class:`ShardedObjective` needs of a process group (structural: nothing to inherit).

    Attributes:
        rank: this process's rank, in ``[0, world_size)``.
        world_size: the number of processes, ``>= 1``.
    """

    rank: int
    world_size: int

    def all_gather(self, tensor: torch.Tensor) -> torch.Tensor:
        """Every rank's ``(n,)`` float64 CPU ``tensor`` (the same ``n`` on all): ``(world_size, n)``, row ``r`` rank ``r``'s."""
        ...


class SingleProcess:
    """The communicator of a world of one process (no collective at all)."""

    rank = 0
    world_size = 1

    def all_gather(self, tensor: torch.Tensor) -> torch.Tensor:
        """``tensor`` as the only row, ``(1, n)``."""
        return tensor.detach().reshape(1, -1).clone()


class TorchDistributedCommunicator:
    """``torch.distributed.all_gather`` on a gloo process group (module docstring).

    Args:
        group: the process group; default the initialised default group when its backend is gloo,
            else a new gloo group of all ranks (``torch.distributed.new_group`` is collective: every
            rank must construct its communicator at the same point of the program).

    Raises:
        ValueError: ``torch.distributed`` is not initialised (launch the Fabric first).
    """

    def __init__(self, group: Any = None) -> None:
        import torch.distributed as dist

        if not (dist.is_available() and dist.is_initialized()):
            raise ValueError("torch.distributed is not initialised: launch the Fabric first (fabric.launch()), "
                             "or call torch.distributed.init_process_group")
        if group is None:
            group = dist.group.WORLD if dist.get_backend() == "gloo" else dist.new_group(backend="gloo")
        self.group = group
        self.rank = int(dist.get_rank(group))
        self.world_size = int(dist.get_world_size(group))

    def all_gather(self, tensor: torch.Tensor) -> torch.Tensor:
        """Every rank's ``(n,)`` float64 CPU tensor, ``(world_size, n)`` (exact: bytes are copied)."""
        import torch.distributed as dist

        t = _cpu_float64(tensor, "all_gather input").reshape(-1).contiguous()
        out = [torch.empty_like(t) for _ in range(self.world_size)]
        dist.all_gather(out, t, group=self.group)
        return torch.stack(out)


def as_communicator(obj: Any) -> Communicator:
    """A :class:`Communicator` of ``obj``: a communicator itself, or one of a launched Lightning Fabric.

    A Fabric of one process gives :class:`SingleProcess`; of several, a
    :class:`TorchDistributedCommunicator` on its process group (module docstring). Lightning is
    never imported here.

    Raises:
        ValueError: ``obj`` is neither, its ``world_size`` is not a positive integer, or its rank is
            outside ``[0, world_size)``.
    """
    if hasattr(obj, "global_rank") and hasattr(obj, "world_size") and hasattr(obj, "launch"):  # a Lightning Fabric
        world = _check_world(obj.world_size, obj.global_rank, type(obj).__name__)
        comm = SingleProcess() if world == 1 else TorchDistributedCommunicator()
    elif isinstance(obj, Communicator):
        comm = obj
    else:
        raise ValueError(f"expected a Communicator (rank, world_size, all_gather) or a launched lightning.fabric.Fabric, "
                         f"got {type(obj).__name__}")
    _check_world(comm.world_size, comm.rank, type(comm).__name__)
    return comm


def _check_world(world: Any, rank: Any, what: str) -> int:
    if isinstance(world, bool) or not isinstance(world, int) or world < 1:
        raise ValueError(f"{what} has world_size {world!r}: it must be an integer >= 1 (the number of processes)")
    if isinstance(rank, bool) or not isinstance(rank, int) or not 0 <= rank < world:
        raise ValueError(f"{what} has rank {rank!r}: it must be an integer in [0, {world}) (world_size {world})")
    return int(world)


def shares(n: int, world: int) -> list[tuple[int, int]]:
    """``world`` contiguous ``[start, stop)`` shares of ``range(n)``, sizes differing by at most one, the larger first."""
    base, extra = divmod(int(n), int(world))
    out, start = [], 0
    for r in range(int(world)):
        stop = start + base + (1 if r < extra else 0)
        out.append((start, stop))
        start = stop
    return out


def _unadapted(objective: Any) -> Any:
    """The callable behind :func:`gen2sm.search.base.as_search_objective`'s adapter (which is made anew on every call)."""
    return objective.fn if isinstance(objective, CallableObjective) else objective


def _cpu_float64(x: Any, what: str) -> torch.Tensor:
    """``x`` as a detached float64 CPU tensor; a tensor on another device is refused (nothing moves silently)."""
    t = torch.as_tensor(x)
    if t.device.type != "cpu":
        raise ValueError(f"{what} is on {t.device}: ShardedObjective gathers float64 CPU tensors; return the losses on the CPU "
                         "(as gen2sm's objectives do)")
    return t.detach().to(torch.float64)


def _call_digest(el: torch.Tensor, az: torch.Tensor, dr: torch.Tensor | None, terms: list[int], grad: bool) -> float:
    """A 48-bit digest of one objective call's inputs (what :meth:`ShardedObjective._gather` compares across ranks)."""
    named = {"el": el, "az": az, **({} if dr is None else {"dr": dr})}
    return _digest({k: v.detach().double() for k, v in named.items()}, (terms, grad, dr is None))


def _digest(tensors: Mapping[str, torch.Tensor], extra: Any = None) -> float:
    """A 48-bit digest of the bytes of named tensors (exactly representable in float64)."""
    h = hashlib.sha256(repr(extra).encode())
    for name in sorted(tensors):
        t = tensors[name].detach().cpu().contiguous().reshape(-1)
        h.update(name.encode())
        h.update(str(t.dtype).encode())
        h.update(t.view(torch.uint8).numpy().tobytes())
    return float(int.from_bytes(h.digest()[:6], "big"))


def check_same_on_all_ranks(tensors: Mapping[str, torch.Tensor], communicator: Communicator, what: str,
                            extra: Any = None) -> None:
    """Raise unless every rank holds byte-identical ``tensors`` (and equal ``extra``), e.g. a reference state
    every rank prepared on its own: sharded losses compare only when all ranks score against the same one.

    Raises:
        ValueError: the ranks differ (which ranks agree with rank 0 is said).
    """
    comm = as_communicator(communicator)
    if comm.world_size == 1:
        return
    seen = comm.all_gather(torch.tensor([_digest(tensors, extra)], dtype=torch.float64))[:, 0]
    if bool((seen != seen[0]).any()):
        differ = [r for r in range(comm.world_size) if seen[r] != seen[0]]
        raise ValueError(f"the ranks hold different {what}s (ranks {differ} differ from rank 0): prepare it once "
                         "('gen2sm prepare') and pass the folder, or make its preparation deterministic")


class ShardedObjective:
    """A :class:`~gen2sm.search.base.SearchObjective` whose calls are split over the ranks of a process group.

    Every rank must make the same calls in the same order (run the same search on the same query):
    the wrapper then returns the same losses and gradients on all ranks (module docstring for the
    two branches, exactness and rows).

    Args:
        objective: the objective to shard (anything :func:`gen2sm.search.base.as_search_objective` takes).
        communicator: a :class:`Communicator` or a launched Lightning Fabric (:func:`as_communicator`).
        few_terms: a call with fewer candidates and fewer terms than ranks: ``"rank0"`` (rank 0
            evaluates it unsharded, the others receive its result) or ``"error"`` (refused).

    Attributes:
        objective: the wrapped objective (this rank's copy).
        communicator: the :class:`Communicator`.
        branches: how many calls took each branch, ``{"candidates": ..., "terms": ..., "rank0": ...}``.

    Raises:
        ValueError: a bad communicator (a world size below 1, a rank out of range) or ``few_terms``.
    """

    def __init__(self, objective: SearchObjective | Any, communicator: Communicator | Any, few_terms: str = "rank0",
                 _family: dict[int, ShardedObjective] | None = None) -> None:
        if few_terms not in FEW_TERMS:
            raise ValueError(f"few_terms must be one of {FEW_TERMS}, got {few_terms!r}")
        self.objective = as_search_objective(objective)
        self.communicator = as_communicator(communicator)
        self.few_terms = few_terms
        self.branches = {"candidates": 0, "terms": 0, "rank0": 0}
        self._call = 0.0  # the digest of the call in flight
        self._rows = int(self.objective.rows)
        # the wrapped stages of one family, by the identity of the objective they wrap (stages share)
        self._family = {} if _family is None else _family
        self._family[id(_unadapted(self.objective))] = self

    # -- the SearchObjective protocol ---------------------------------------------------------------
    @property
    def world_size(self) -> int:
        """The number of ranks."""
        return int(self.communicator.world_size)

    @property
    def rank(self) -> int:
        """This process's rank."""
        return int(self.communicator.rank)

    @property
    def n_terms(self) -> int:
        """The wrapped objective's number of terms."""
        return int(self.objective.n_terms)

    @property
    def rows(self) -> int:
        """Denoiser rows spent, summed over all ranks (the wrapped objective's own with one rank)."""
        return int(self.objective.rows) if self.world_size == 1 else self._rows

    @property
    def sgd_lr_scale(self) -> float:
        """The wrapped objective's ``sgd_lr_scale`` (1 when it has none)."""
        return float(getattr(self.objective, "sgd_lr_scale", 1.0))

    @property
    def term_viewpoints(self) -> torch.Tensor | None:
        """The wrapped objective's optional ``term_viewpoints`` (``(n_terms, 2)`` degrees, read by
        :class:`gen2sm.search.HalvingGridSearch`), or ``None`` when it has none."""
        return getattr(_unadapted(self.objective), "term_viewpoints", None)

    def stage(self, purpose: str) -> ShardedObjective:
        """The wrapped objective's stage of ``purpose``, wrapped once (stages share one family: a second call,
        or the stage's own ``stage`` back, returns the same wrapper)."""
        inner = self.objective.stage(purpose)
        found = self._family.get(id(_unadapted(inner)))
        if found is not None and _unadapted(found.objective) is _unadapted(inner):
            return found
        return ShardedObjective(inner, self.communicator, self.few_terms, _family=self._family)

    def __call__(self, elevation: Any, azimuth: Any, d_radius: Any = None, terms: Terms = None) -> torch.Tensor:
        """Loss of each candidate, ``(K,)`` float64, the same on every rank; differentiable if an input requires grad
        (the gradients are then computed with the loss, through ``value_and_grad``)."""
        if self.world_size == 1:
            return self.objective(elevation, azimuth, d_radius, terms=terms)
        el, az, dr = Objective.candidates(elevation, azimuth, d_radius)
        if torch.is_grad_enabled() and (el.requires_grad or az.requires_grad or dr.requires_grad):
            return _ShardedLoss.apply(el, az, dr, self, terms)
        return self._run(el.detach(), az.detach(), None if d_radius is None else dr.detach(), terms, grad=False)[0]

    def value_and_grad(
        self, elevation: Any, azimuth: Any, d_radius: Any = None, terms: Terms = None
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
        """Loss and its gradients with respect to elevation, azimuth and d_radius, each ``(K,)`` float64, the same on every rank."""
        if self.world_size == 1:
            return self.objective.value_and_grad(elevation, azimuth, d_radius, terms=terms)
        el, az, dr = Objective.candidates(elevation, azimuth, d_radius)
        loss, g_el, g_az, g_dr = self._run(el.detach(), az.detach(), dr.detach(), terms, grad=True)
        return loss, g_el, g_az, g_dr

    # -- internals ---------------------------------------------------------------------------------
    def _terms(self, terms: Terms) -> list[int]:
        """The call's term indices (``None``: all; a slice resolved against ``n_terms``)."""
        n = self.n_terms
        if terms is None:
            return list(range(n))
        if isinstance(terms, slice):
            return list(range(n))[terms]
        idx = torch.as_tensor(terms, dtype=torch.int64).reshape(-1)
        if idx.numel() == 0:
            raise ValueError("terms is empty; pass None to use all terms")
        if int(idx.min()) < 0 or int(idx.max()) >= n:
            raise ValueError(f"terms must be indices in [0, {n}), got {idx.tolist()}")
        return [int(i) for i in idx]

    def _local(self, el: torch.Tensor, az: torch.Tensor, dr: torch.Tensor | None, terms: Terms, grad: bool) -> list[torch.Tensor]:
        """This rank's evaluation: ``[loss]`` or ``[loss, g_el, g_az, g_dr]``, each ``(k,)`` float64 CPU."""
        if grad:
            out = list(self.objective.value_and_grad(el, az, dr, terms=terms))
        else:
            with torch.no_grad():
                out = [self.objective(el, az, dr, terms=terms)]
        parts = [_cpu_float64(x, f"{type(self.objective).__name__}'s output").reshape(-1) for x in out]
        for p in parts:
            if p.numel() != el.numel():
                raise ValueError(f"{type(self.objective).__name__} returned {p.numel()} values for {el.numel()} candidates")
        return parts

    def _run(self, el: torch.Tensor, az: torch.Tensor, dr: torch.Tensor | None, terms: Terms,
             grad: bool) -> list[torch.Tensor]:
        """One sharded call (module docstring): the losses (and gradients) of all candidates, on every rank."""
        world, rank, K = self.world_size, self.rank, int(el.numel())
        n_parts = 4 if grad else 1
        before = int(self.objective.rows)
        idx = self._terms(terms)  # validated on every rank before any collective
        self._call = _call_digest(el, az, dr, idx, grad)
        if K >= world:
            self.branches["candidates"] += 1
            spans = shares(K, world)
            a, b = spans[rank]
            width = spans[0][1] - spans[0][0]  # the largest share
            local = self._local(el[a:b], az[a:b], None if dr is None else dr[a:b], terms, grad)
            payload = torch.zeros(n_parts, width, dtype=torch.float64)
            for i, p in enumerate(local):
                payload[i, : b - a] = p
            got = self._gather(payload.reshape(-1), before)
            out = torch.empty(n_parts, K, dtype=torch.float64)
            for q, (aq, bq) in enumerate(spans):
                out[:, aq:bq] = got[q].reshape(n_parts, width)[:, : bq - aq]
            return list(out)
        if len(idx) >= world:
            self.branches["terms"] += 1
            a, b = shares(len(idx), world)[rank]
            local = self._local(el, az, dr, idx[a:b], grad)
            got = self._gather(torch.stack(local).reshape(-1), before).reshape(world, n_parts, K)
            total = got[0].clone()
            for q in range(1, world):  # the same order on every rank: identical sums everywhere
                total = total + got[q]
            return list(total)
        if self.few_terms == "error":
            raise ValueError(
                f"cannot shard a call of {K} candidate(s) on {len(idx)} term(s) over {world} ranks: a call with fewer candidates "
                f"than ranks is split by terms, and {type(self.objective).__name__} has n_terms={self.n_terms} for this call; "
                "use fewer devices, or few_terms='rank0' to evaluate such calls on rank 0 only"
            )
        self.branches["rank0"] += 1
        local = self._local(el, az, dr, terms, grad) if rank == 0 else [torch.zeros(K, dtype=torch.float64)] * n_parts
        got = self._gather(torch.stack(local).reshape(-1), before)
        return list(got[0].reshape(n_parts, K))

    def _gather(self, payload: torch.Tensor, rows_before: int) -> torch.Tensor:
        """All ranks' ``payload`` ``(world, n)``; their row increments since ``rows_before`` are added to :attr:`rows`.

        The digest of each rank's call travels with it: ranks that made different calls (a search that
        diverged) are refused on every rank at once, instead of mixing losses of different candidates.
        """
        spent = float(int(self.objective.rows) - rows_before)
        got = self.communicator.all_gather(torch.cat([payload, torch.tensor([spent, self._call], dtype=torch.float64)]))
        if tuple(got.shape) != (self.world_size, payload.numel() + 2):
            raise ValueError(f"all_gather returned shape {tuple(got.shape)}, expected {(self.world_size, payload.numel() + 2)}")
        calls = got[:, -1]
        if bool((calls != calls[0]).any()):
            differ = [r for r in range(self.world_size) if calls[r] != calls[0]]
            raise ValueError(
                f"the ranks made different objective calls (ranks {differ} differ from rank 0): every rank must run the same "
                "search on the same reference and query, with any random draw seeded alike (e.g. CMA-ES seeds NumPy's global "
                "generator, one per process)"
            )
        self._rows += int(round(float(got[:, -2].sum())))
        return got[:, :-2]


class _ShardedLoss(torch.autograd.Function):
    """The sharded loss as a differentiable function of the candidates: the gradients come with it from
    :meth:`ShardedObjective.value_and_grad` (first order only)."""

    @staticmethod
    def forward(ctx: Any, el: torch.Tensor, az: torch.Tensor, dr: torch.Tensor, sharded: ShardedObjective,
                terms: Terms) -> torch.Tensor:
        with torch.enable_grad():
            loss, g_el, g_az, g_dr = sharded._run(el.detach(), az.detach(), dr.detach(), terms, grad=True)
        ctx.save_for_backward(g_el, g_az, g_dr)
        return loss

    @staticmethod
    def backward(ctx: Any, grad: torch.Tensor) -> tuple[Any, ...]:
        g_el, g_az, g_dr = ctx.saved_tensors
        out = [grad * g if need else None for g, need in zip((g_el, g_az, g_dr), ctx.needs_input_grad[:3])]
        return (*out, None, None)
