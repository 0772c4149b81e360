"""ShardedObjective and ``gen2sm estimate --devices N``: one query's candidates split over ranks give one process's answer.

Three levels:

* the wrapper's logic on the pure-python toy objective (:class:`_toy.Quadratic`) over an in-process
  world of threads (:class:`ThreadWorld`: ``all_gather`` through a barrier), worlds of 1, 2 and 3;
* :meth:`gen2sm.Gen2SM.shard` on the analytic toy backbone over threads (grid + SGD, the roll search);
* the real thing (``-m slow``: fresh processes): a 2-process gloo group (``torch.distributed``) on the
  tiny random Zero123's two-side objective, and the ``gen2sm estimate --devices 2 --accelerator cpu``
  command (Lightning Fabric, DDP) against ``--devices 1``.

Why the tiny-Zero123 losses are compared within 1e-6 relative and not bit for bit: a sharded call
sends a share of the rows through the model, batched differently from one process's chunks, and a
batched float32 kernel may round a row differently in another batch; the terms branch also sums the
float64 term losses in another order (measured: losses up to 3e-8 relative; gradients up to 2e-6 of their
largest component, the float32 backward rounding more). The toy objectives are elementwise in the
candidates, so their candidate branch is bit-identical.
"""

import json
import os
import signal
import subprocess
import sys
import textwrap
import threading
import warnings
from pathlib import Path

import numpy as np
import pytest
import torch
from _toy import Quadratic, ToyBackbone, toy_view

import gen2sm
from gen2sm import Gen2SM
from gen2sm.distributed import (
    ShardedObjective, SingleProcess, TorchDistributedCommunicator, as_communicator, check_same_on_all_ranks, shares,
)
from gen2sm.generators import BackboneGenerator
from gen2sm.scores import TwoSideScore
from gen2sm.search import Chain, GridSearch, RollSearch, SGDRefine
from gen2sm.search.base import autograd_value_and_grad

ROOT = Path(gen2sm.__file__).resolve().parents[1]


class ThreadWorld:
    """An in-process world of ``size`` ranks, one thread each; :meth:`run` calls ``fn(comm)`` on every rank."""

    class Comm:
        def __init__(self, world, rank):
            self.world, self.rank, self.world_size = world, rank, world.size
            self.gathers = 0

        def all_gather(self, tensor):
            w = self.world
            w.slots[self.rank] = tensor.detach().double().reshape(-1).clone()
            w.barrier.wait()
            out = torch.stack(w.slots)
            w.barrier.wait()  # every rank has read the slots before the next gather overwrites them
            self.gathers += 1
            return out

    def __init__(self, size):
        self.size = size
        self.slots = [None] * size
        self.barrier = threading.Barrier(size, timeout=60)

    def run(self, fn):
        results, errors = [None] * self.size, [None] * self.size

        def body(rank):
            try:
                results[rank] = fn(ThreadWorld.Comm(self, rank))
            except BaseException as exc:  # noqa: BLE001 (reported below)
                errors[rank] = exc
                self.barrier.abort()

        threads = [threading.Thread(target=body, args=(r,)) for r in range(self.size)]
        for t in threads:
            t.start()
        for t in threads:
            t.join()
        first = next((e for e in errors if e is not None and not isinstance(e, threading.BrokenBarrierError)), None)
        if first is not None or any(e is not None for e in errors):
            raise first or next(e for e in errors if e is not None)
        return results


def _inputs(k, seed=0):
    g = torch.Generator().manual_seed(seed)
    el = torch.rand(k, generator=g, dtype=torch.float64) * 80.0
    az = torch.rand(k, generator=g, dtype=torch.float64) * 360.0
    dr = torch.rand(k, generator=g, dtype=torch.float64) * 0.2 - 0.1
    return el, az, dr


def _relative(a, b):
    a, b = torch.as_tensor(a, dtype=torch.float64), torch.as_tensor(b, dtype=torch.float64)
    return float(((a - b).abs() / b.abs().clamp_min(1e-30)).max())


# -- the wrapper on the toy objective, worlds of threads ---------------------------------------------------------------
def test_shares_are_contiguous_balanced_and_cover_everything():
    assert shares(7, 3) == [(0, 3), (3, 5), (5, 7)]
    assert shares(4, 2) == [(0, 2), (2, 4)]
    assert shares(2, 3) == [(0, 1), (1, 2), (2, 2)]


@pytest.mark.parametrize("world", [2, 3])
@pytest.mark.parametrize("terms", [None, [1, 3], slice(0, None, 2)])
def test_many_candidates_are_split_and_gathered_in_order(world, terms):
    el, az, dr = _inputs(7)
    single = Quadratic(n_terms=4)
    loss1 = single(el, az, dr, terms=terms)
    vg1 = ShardedObjective(Quadratic(n_terms=4), SingleProcess()).value_and_grad(el, az, dr, terms=terms)

    def rank(comm):
        inner = Quadratic(n_terms=4)
        obj = ShardedObjective(inner, comm)
        loss = obj(el, az, dr, terms=terms)
        rows_after_call = obj.rows
        vg = obj.value_and_grad(el, az, dr, terms=terms)
        seen = [c["elevation"] for c in inner.calls]
        return loss, vg, rows_after_call, obj.rows, seen, dict(obj.branches), comm.gathers

    out = ThreadWorld(world).run(rank)
    for loss, vg, rows_call, rows, seen, branches, gathers in out:
        assert torch.equal(loss, loss1)  # elementwise objective: bit-identical
        for got, want in zip(vg, vg1):
            assert torch.equal(got, want)
        assert rows_call == single.rows and rows == 2 * single.rows  # the rows of all ranks, as one process
        assert branches == {"candidates": 2, "terms": 0, "rank0": 0} and gathers == 2
    # each candidate evaluated by exactly one rank, in contiguous shares
    for r, (a, b) in enumerate(shares(7, world)):
        assert torch.equal(out[r][4][0], el[a:b])
    assert torch.equal(torch.cat([o[4][0] for o in out]), el)


@pytest.mark.parametrize("world,k", [(2, 1), (3, 1), (3, 2)])
@pytest.mark.parametrize("terms", [None, slice(1, None, 2), [0, 2, 3, 5, 6]])
def test_few_candidates_split_the_terms_and_sum(world, k, terms):
    el, az, dr = _inputs(k, seed=1)
    n_terms = 7
    single = Quadratic(n_terms=n_terms)
    loss1 = single(el, az, dr, terms=terms)
    rows_call = single.rows
    vg1 = ShardedObjective(Quadratic(n_terms=n_terms), SingleProcess()).value_and_grad(el, az, dr, terms=terms)

    def rank(comm):
        inner = Quadratic(n_terms=n_terms)
        obj = ShardedObjective(inner, comm)
        loss = obj(el, az, dr, terms=terms)
        rows = obj.rows
        vg = obj.value_and_grad(el, az, dr, terms=terms)
        return loss, vg, rows, obj.rows, [c["terms"] for c in inner.calls], dict(obj.branches)

    out = ThreadWorld(world).run(rank)
    for loss, vg, rows, rows2, _, branches in out:
        assert _relative(loss, loss1) < 1e-12  # a sum over terms in another order
        for got, want in zip(vg, vg1):
            assert torch.allclose(got, want, rtol=1e-12, atol=1e-15)
        assert rows == rows_call and rows2 == 2 * rows_call
        assert branches == {"candidates": 0, "terms": 2, "rank0": 0}
    assert torch.equal(out[0][0], out[-1][0])  # every rank holds the same sum
    wanted = list(range(n_terms)) if terms is None else list(range(n_terms))[terms] if isinstance(terms, slice) else terms
    used = [t for o in out for t in o[4][0]]
    assert used == wanted  # the terms are partitioned over the ranks, contiguously


def test_fewer_terms_than_ranks_run_on_rank_0_or_are_refused():
    el, az, dr = _inputs(1, seed=2)
    single = Quadratic(n_terms=1)
    loss1 = single(el, az, dr)

    def rank(comm):
        inner = Quadratic(n_terms=1)
        obj = ShardedObjective(inner, comm)
        loss = obj(el, az, dr)
        return loss, obj.rows, len(inner.calls), dict(obj.branches)

    out = ThreadWorld(2).run(rank)
    assert [o[2] for o in out] == [1, 0]  # rank 0 evaluated, rank 1 waited
    for loss, rows, _, branches in out:
        assert torch.equal(loss, loss1) and rows == single.rows and branches["rank0"] == 1

    def strict(comm):
        return ShardedObjective(Quadratic(n_terms=1), comm, few_terms="error")(el, az, dr)

    with pytest.raises(ValueError, match="cannot shard a call of 1 candidate.*n_terms=1.*few_terms='rank0'"):
        ThreadWorld(2).run(strict)


def test_a_world_of_one_is_a_pass_through():
    class NoGather(SingleProcess):
        def all_gather(self, tensor):
            raise AssertionError("a world of one must not communicate")

    el, az, dr = _inputs(3, seed=3)
    inner, plain = Quadratic(n_terms=4), Quadratic(n_terms=4)
    obj = ShardedObjective(inner, NoGather())
    assert torch.equal(obj(el, az, dr, terms=[0, 1]), plain(el, az, dr, terms=[0, 1]))
    assert torch.equal(obj(el[:1], az[:1]), plain(el[:1], az[:1]))
    assert obj.rows == inner.rows == plain.rows and obj.n_terms == 4 and obj.sgd_lr_scale == 1.0
    assert obj.stage("refine") is obj  # the toy has no stages: itself
    est = Gen2SM(ToyBackbone(), TwoSideScore(generator=BackboneGenerator(n_views=4)), Chain([GridSearch()]), progress=False)
    assert est.shard(SingleProcess()).communicator is None  # nothing wrapped at all
    assert est.shard(None).communicator is None


def test_bad_input_is_refused():
    class Comm:
        def __init__(self, rank, world_size):
            self.rank, self.world_size = rank, world_size

        def all_gather(self, tensor):
            return tensor[None]

    with pytest.raises(ValueError, match="world_size 0: it must be an integer >= 1"):
        ShardedObjective(Quadratic(), Comm(0, 0))
    with pytest.raises(ValueError, match=r"rank 2: it must be an integer in \[0, 2\)"):
        ShardedObjective(Quadratic(), Comm(2, 2))
    with pytest.raises(ValueError, match="expected a Communicator"):
        ShardedObjective(Quadratic(), object())
    with pytest.raises(ValueError, match="few_terms must be one of"):
        ShardedObjective(Quadratic(), SingleProcess(), few_terms="all")
    with pytest.raises(ValueError, match="torch.distributed is not initialised"):
        TorchDistributedCommunicator()
    with pytest.raises(ValueError, match="expected a Communicator"):
        Gen2SM(ToyBackbone(), TwoSideScore(generator=BackboneGenerator(n_views=4)), Chain([GridSearch()])).shard("fabric")

    class OnMeta(Quadratic):
        def __call__(self, *args, **kwargs):
            return super().__call__(*args, **kwargs).to("meta")

    def rank(comm):
        obj = ShardedObjective(Quadratic(), comm)
        with pytest.raises(ValueError, match="same length"):
            obj([1.0, 2.0], [3.0])  # refused before any collective, alike on every rank
        with pytest.raises(ValueError, match=r"terms must be indices in \[0, 4\)"):
            obj([1.0], [3.0], terms=[4])
        with pytest.raises(ValueError, match="is on meta.*float64 CPU"):
            ShardedObjective(OnMeta(), comm)([1.0], [3.0])
        return True

    assert ThreadWorld(2).run(rank) == [True, True]


def test_the_sharded_call_is_differentiable():
    el, az, dr = _inputs(2, seed=4)
    leaves = [x.clone().requires_grad_(True) for x in (el, az, dr)]
    Quadratic(n_terms=4)(*leaves).sum().backward()
    want = [x.grad for x in leaves]

    def rank(comm):
        obj = ShardedObjective(Quadratic(n_terms=4), comm)
        out = []
        for k in (1, 2):  # fewer candidates than the 3 ranks: the terms branch (4 terms over 3 ranks)
            xs = [x[:k].clone().requires_grad_(True) for x in (el, az, dr)]
            obj(*xs).sum().backward()
            out.append([x.grad for x in xs])
        return out

    for per_rank in ThreadWorld(3).run(rank):
        for k, grads in zip((1, 2), per_rank):
            for got, w in zip(grads, want):
                assert torch.allclose(got, w[:k], rtol=1e-12, atol=1e-15)


def test_stages_are_wrapped_once_and_share_a_family():
    class Staged(Quadratic):
        def __init__(self, family=None, purpose="search"):
            super().__init__(n_terms=4)
            self.family = {} if family is None else family
            self.family[purpose] = self
            self.sgd_lr_scale, self.term_viewpoints = 64.0, torch.zeros(4, 2, dtype=torch.float64)

        def value_and_grad(self, elevation, azimuth, d_radius=None, terms=None):  # the whole protocol, as an Objective
            return autograd_value_and_grad(self, elevation, azimuth, d_radius, terms)

        def stage(self, purpose):
            return self.family.get(purpose) or Staged(self.family, purpose)

    def rank(comm):
        obj = ShardedObjective(Staged(), comm)
        refine = obj.stage("refine")
        assert refine is obj.stage("refine") and refine.stage("search") is obj and obj.stage("search") is obj
        assert refine.objective is obj.objective.family["refine"]
        assert obj.sgd_lr_scale == 64.0 and obj.term_viewpoints.shape == (4, 2)
        refine([1.0, 2.0], [3.0, 4.0])
        return obj.rows, refine.rows

    assert ThreadWorld(2).run(rank) == [(0, 8), (0, 8)]  # each stage counts its own rows, over both ranks
    assert ShardedObjective(Quadratic(), SingleProcess()).term_viewpoints is None


# -- Gen2SM.shard on the toy backbone, worlds of threads ---------------------------------------------------------------
def _toy_estimator(roll=None):
    score = TwoSideScore(generator=BackboneGenerator(n_views=8), n_samples=1, n_samples_refine=1)
    return Gen2SM(ToyBackbone(), score, Chain([GridSearch(), SGDRefine(iterations=3)]), progress=False, roll=roll)


#: the roll search without its joint CMA-ES: the cma package seeds NumPy's global generator, which threads
#: share (processes do not), so threads would draw different CMA-ES candidates (refused: see the next test)
ROLL = RollSearch(range=(-15.0, 15.0), step=15.0, iterations=0, extra_iterations=0)


@pytest.mark.parametrize("roll", [None, ROLL])
def test_a_sharded_estimate_gives_one_process_estimate(roll):
    ref, query = toy_view(30.0, 15.0, known_elevation=30.0), toy_view(50.0, 150.0)
    one = _toy_estimator(roll)
    want = one.estimate(one.prepare_reference(ref), query)

    def rank(comm):
        est = _toy_estimator(roll).shard(comm)
        return est.estimate(est.prepare_reference(ref), query), sum(c["rows"] for c in est.backbone.calls)

    out = ThreadWorld(2).run(rank)
    assert [spent for _, spent in out] != [want.rows, want.rows] and sum(spent for _, spent in out) == want.rows  # shared
    for got, _ in out:
        assert got.elevation == pytest.approx(want.elevation, abs=1e-6) and got.azimuth == pytest.approx(want.azimuth, abs=1e-6)
        assert got.roll == pytest.approx(want.roll, abs=1e-6) and got.d_radius == pytest.approx(want.d_radius, abs=1e-9)
        assert got.rows == want.rows and len(got.trace) == len(want.trace)
        assert _relative(got.score, want.score) < 1e-6
        assert torch.allclose(got.rotation, want.rotation, atol=1e-9)


def test_ranks_that_make_different_calls_are_refused():
    def rank(comm):
        obj = ShardedObjective(Quadratic(n_terms=4), comm)
        assert torch.equal(obj([10.0, 20.0], [0.0, 90.0]), Quadratic(n_terms=4)([10.0, 20.0], [0.0, 90.0]))
        obj([10.0, 20.0 + comm.rank], [0.0, 90.0])  # a search that diverged on rank 1

    with pytest.raises(ValueError, match=r"ranks made different objective calls \(ranks \[1\] differ from rank 0\)"):
        ThreadWorld(2).run(rank)


def test_ranks_with_different_references_are_refused():
    def rank(comm):
        est = _toy_estimator().shard(comm)
        state = est.prepare_reference(toy_view(30.0, 15.0 + 10.0 * comm.rank, known_elevation=30.0))
        return est.estimate(state, toy_view(50.0, 150.0))

    with pytest.raises(ValueError, match=r"ranks hold different reference states \(ranks \[1\] differ from rank 0\)"):
        ThreadWorld(2).run(rank)
    same = {"x": torch.arange(4.0)}
    assert ThreadWorld(2).run(lambda comm: check_same_on_all_ranks(same, as_communicator(comm), "thing")) == [None, None]


# -- a real 2-process gloo group on the tiny random Zero123 ------------------------------------------------------------
TINY = ["backbone=tiny_random", "n_views=2", "n_samples=1", "n_samples_refine=1", "search=grid",
        "generator.generation.steps=2", "progress=false"]

#: one rank of a 2-process gloo group: the tiny Zero123's two-side objective (2 terms, 4 rows a candidate), sharded and not
WORKER = textwrap.dedent("""
    import sys, numpy as np, torch, torch.distributed as dist
    from gen2sm import Gen2SM, load_view
    from gen2sm.distributed import ShardedObjective, TorchDistributedCommunicator
    rank, world, folder, overrides = int(sys.argv[1]), int(sys.argv[2]), sys.argv[3], sys.argv[4:]
    dist.init_process_group("gloo", init_method=f"file://{folder}/rendezvous", rank=rank, world_size=world)
    est = Gen2SM.from_config("light", overrides)
    img = np.full((64, 64, 3), 255, np.uint8); img[8:40, 10:34] = (200, 40, 40); img[20:30, 16:52] = (40, 160, 60)
    state = est.prepare_reference(load_view(img, elevation=30.0, name="ref"))
    query = load_view(np.ascontiguousarray(img[:, ::-1]), name="query")
    g = torch.Generator().manual_seed(0)
    el, az, dr = (torch.rand(3, generator=g, dtype=torch.float64) * s for s in (60.0, 360.0, 0.1))

    def run(obj):
        out = {"many": obj(el, az, dr),                                  # 3 candidates >= 2 ranks: split
               "many_grad": obj.value_and_grad(el[:2], az[:2], dr[:2]),  # 2 candidates: split
               "one": obj(el[:1], az[:1], dr[:1]),                       # 1 candidate: the 2 terms split
               "one_grad": obj.value_and_grad(el[:1], az[:1], dr[:1]),
               "one_term": obj(el[:1], az[:1], terms=[1])}               # 1 candidate, 1 term: rank 0 alone
        refine = obj.stage("refine")
        out["refine_grad"] = refine.value_and_grad(el[:1], az[:1], dr[:1])
        out["rows"], out["refine_rows"] = obj.rows, refine.rows
        return out

    sharded = ShardedObjective(est.score.objective(est.backbone, state, query), TorchDistributedCommunicator())
    result = {"sharded": run(sharded), "branches": sharded.branches}
    if rank == 1:  # one process's values, while rank 0 writes
        result["single"] = run(est.score.objective(est.backbone, state, query))
    torch.save(result, f"{folder}/rank{rank}.pt")
    # no rank tears its group down while another still runs: a peer's early exit once aborted the other one in gloo's
    # teardown (SIGABRT, "terminate called without an active exception", in CI on a busy machine)
    dist.barrier()
    open(f"{folder}/done{rank}", "w").close()
    dist.destroy_process_group()
""")


#: what a process prints when a C++ thread of gloo's is still joinable at teardown (torch's, seen once in CI)
TEARDOWN_ABORT = "terminate called without an active exception"


def _env():
    return {**os.environ, "PYTHONPATH": str(ROOT), "OMP_NUM_THREADS": "1", "HF_HUB_OFFLINE": "1", "TQDM_DISABLE": "1"}


def _close(got, want, key):
    """Losses within 1e-6 relative (measured: up to 3e-8); each gradient within 1e-5 of the gradient's largest component
    (measured: up to 2e-6, on d_radius): the float32 backward through the UNet rounds differently in other batches, and
    the rows' gradients cancel in the sum, so a small component's own relative difference says little."""
    if isinstance(want, torch.Tensor):
        assert _relative(got, want) < 1e-6, key
        return
    assert _relative(got[0], want[0]) < 1e-6, key
    scale = max(float(g.abs().max()) for g in want[1:]) or 1.0
    for g, w in zip(got[1:], want[1:]):
        assert float((g - w).abs().max()) <= 1e-5 * scale, key


@pytest.mark.slow  # ~50-90 s on the shared 2-core CPU (two fresh processes, each building the tiny Zero123)
def test_two_gloo_processes_give_one_process_losses_gradients_and_rows(tmp_path):
    procs = [subprocess.Popen([sys.executable, "-c", WORKER, str(r), "2", str(tmp_path), *TINY], env=_env(),
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True) for r in range(2)]
    for rank, p in enumerate(procs):
        _, err = p.communicate(timeout=300)
        if p.returncode == -signal.SIGABRT and err.strip().endswith(TEARDOWN_ABORT) and (tmp_path / f"done{rank}").exists():
            warnings.warn(f"rank {rank} aborted in gloo's teardown after its work was done and saved: {TEARDOWN_ABORT}")
            continue  # torch's teardown, not what this test checks: the saved values are still compared below
        assert p.returncode == 0, f"rank {rank} exited with {p.returncode} (results written: " \
            f"{sorted(f.name for f in tmp_path.glob('rank*.pt'))}):\n{err[-3000:]}"
    r0, r1 = (torch.load(tmp_path / f"rank{r}.pt", weights_only=False) for r in range(2))
    assert r0["branches"] == r1["branches"] == {"candidates": 2, "terms": 2, "rank0": 1}
    one = r1["single"]
    for key, want in one.items():
        if key.endswith("rows"):
            assert r0["sharded"][key] == r1["sharded"][key] == want, key  # all ranks' rows: one process's
            continue
        got, other = r0["sharded"][key], r1["sharded"][key]
        pairs = [(got, other)] if isinstance(got, torch.Tensor) else list(zip(got, other))
        assert all(torch.equal(a, b) for a, b in pairs), key  # every rank holds bit-identical values
        _close(got, want, key)  # not bit-identical to one process: the model's batches differ (module docstring)


# -- gen2sm estimate --devices 2 -----------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def images(tmp_path_factory):
    from PIL import Image

    d = tmp_path_factory.mktemp("shard_cli")
    for name, (y, x) in {"ref": (8, 10), "query": (14, 6)}.items():
        img = np.full((64, 64, 3), 255, np.uint8)
        img[y:y + 30, x:x + 24] = (200, 40, 40)
        img[y + 10:y + 20, x + 5:x + 40] = (40, 160, 60)
        Image.fromarray(img).save(d / f"{name}.png")
    return d


#: one process, checking that Lightning was never imported
ONE_PROCESS = ("import sys\nfrom gen2sm.cli import main\nrc = main(sys.argv[1:])\n"
               "assert not any(m == 'lightning' or m.startswith('lightning.') for m in sys.modules), 'Lightning imported'\n"
               "sys.exit(rc)\n")


@pytest.mark.slow  # ~60-180 s on the shared 2-core CPU (three fresh processes, the Fabric launch)
def test_estimate_on_two_cpu_processes_prints_one_process_estimate_once(images):
    args = ["estimate", str(images / "ref.png"), str(images / "query.png"), "--ref-elevation", "30", "--query-elevation", "30",
            "--config", "light", "--quiet", "--json", "backbone=tiny_random", "n_views=2", "n_samples=1", "search=grid", "score_at_pose=true",
            "+search.strategies.grid.azimuth_step=90", "generator.generation.steps=2"]
    one = subprocess.run([sys.executable, "-c", ONE_PROCESS, *args, "--devices", "1"], env=_env(), capture_output=True,
                         text=True, timeout=240)
    assert one.returncode == 0, one.stderr[-3000:]
    two = subprocess.run([sys.executable, "-m", "gen2sm.cli", *args, "--devices", "2", "--accelerator", "cpu"], env=_env(),
                         capture_output=True, text=True, timeout=240)
    assert two.returncode == 0, two.stderr[-3000:]
    a, b = json.loads(one.stdout), json.loads(two.stdout)  # one JSON object each: rank 1 printed nothing
    assert one.stdout.count('"rows"') == two.stdout.count('"rows"') == 1 and "Starting with 2 processes" in two.stderr
    assert set(a) == set(b)
    assert b["elevation"] == pytest.approx(a["elevation"], abs=1e-6) and b["azimuth"] == pytest.approx(a["azimuth"], abs=1e-6)
    assert b["rows"] == a["rows"] and b["evaluations"] == a["evaluations"]
    assert _relative(b["score"], a["score"]) < 1e-6
    np.testing.assert_allclose(b["rotation"], a["rotation"], atol=1e-9)


def test_estimate_devices_flags_are_documented_and_checked(images, capsys):
    from gen2sm.cli import main

    with pytest.raises(SystemExit):
        main(["estimate", "--help"])
    text = capsys.readouterr().out
    assert "--devices" in text and "--accelerator" in text
    for bad in ("0", "two", "-1"):
        rc = main(["estimate", str(images / "ref.png"), str(images / "query.png"), "--devices", bad, "backbone=tiny_random"])
        assert rc == 2
        assert "--devices must be a positive integer or 'auto'" in capsys.readouterr().err
