"""The measured rows-per-call memory budget of gen2sm.backbones.memory, on the tiny Zero123."""

import pytest
import torch

from gen2sm.backbones import memory
from gen2sm.backbones.memory import GB, _LiveBytes, row_memory, rows_for_budget
from gen2sm.backbones.zero123 import Zero123Backbone, random_components


@pytest.fixture(scope="module")
def model():
    memory.clear_cache()
    return Zero123Backbone.from_components(*random_components("tiny", seed=0))


def test_live_bytes_counts_allocations_and_frees():
    x = torch.ones(250_000)  # 1 MB, allocated before: not counted
    with _LiveBytes() as live:
        y = x * 2  # +1 MB
        z = y * 3  # +1 MB: peak 2 MB
        del y
        w = z.view(-1)[:10]  # a view allocates nothing
        v = z + 1  # +1 MB after y was freed: still 2 MB
        z.mul_(2)  # in place: nothing
    assert live.peak == 2_000_000 and w.numel() == 10 and v.numel() == 250_000


def test_estimate_is_measured_and_sane(model):
    nograd, grad = row_memory(model, grad=False), row_memory(model, grad=True)
    assert nograd.method == "live tensors" and nograd.dtype == "float32"
    weights = sum(p.numel() * p.element_size() for p in model.parameters()) + sum(b.numel() * b.element_size() for b in model.buffers())
    assert nograd.weight_bytes == weights
    # a row of the tiny UNet's activations: more than its output, less than 100 MB
    assert 4 * 32 * 32 * 4 < nograd.per_row_bytes < grad.per_row_bytes < 1e8
    # with gradients the saved activations are most of a row's memory
    assert 0 < grad.saved_per_row_bytes <= grad.per_row_bytes
    assert row_memory(model, grad=True) is row_memory(model, grad=True)  # cached
    assert grad.bytes_for(3) == grad.weight_bytes + grad.fixed_bytes + 3 * grad.per_row_bytes


def test_rows_monotone_in_budget_and_grad_below_nograd(model):
    budgets = [0.05, 0.1, 0.5, 1.0, 8.0]
    for grad in (False, True):
        rows = [rows_for_budget(model, b, grad) for b in budgets]
        assert rows == sorted(rows) and rows[0] >= 1
    for b in budgets:
        assert rows_for_budget(model, b, True) < rows_for_budget(model, b, False)
    mem = row_memory(model, True)
    n = rows_for_budget(model, 1.0, True)
    assert mem.bytes_for(n) <= 1.0 * GB < mem.bytes_for(n + 1)


def test_too_small_budget_names_the_minimum(model):
    need = row_memory(model, True).bytes_for(1) / GB
    with pytest.raises(ValueError, match=f"at least {need:.3g} GB"):
        rows_for_budget(model, need * 0.5, True)
    for bad in (0, -1.0, "2", True):
        with pytest.raises(ValueError, match="positive number"):
            rows_for_budget(model, bad, False)


def test_dtype_scaling(model):
    f32, bf16 = row_memory(model, False), row_memory(model, False, dtype="bfloat16")
    assert bf16.dtype == "bfloat16" and bf16.measured_dtype == "float32"
    assert bf16.per_row_bytes == f32.per_row_bytes // 2
    assert rows_for_budget(model, 0.2, False, dtype=torch.bfloat16) > rows_for_budget(model, 0.2, False)


def test_cache_key_follows_the_options(model):
    a = row_memory(model, False)
    model.configure(share_prefix=True)
    try:
        b = row_memory(model, False)  # measured again: the savings change the forward
        assert b is not a and b.per_row_bytes > 0
    finally:
        model.configure(share_prefix=False)
    assert row_memory(model, False) is a


def test_measures_from_inside_inference_mode(model):
    before = row_memory(model, True)
    memory.clear_cache()
    with torch.inference_mode():  # e.g. a score choosing its chunk sizes inside no-grad code
        again = row_memory(model, True)
    assert again is not before and again.per_row_bytes == before.per_row_bytes
