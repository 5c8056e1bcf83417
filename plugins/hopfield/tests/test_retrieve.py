"""retrieve(): the reference vectors of the original implementation, batching and the class term."""

from __future__ import annotations

import pytest
import torch

from fir_memory_hopfield import retrieve


def _case(arrays, index):
    return [torch.from_numpy(arrays[f"case{index}_{key}"]) for key in ("stored", "queries", "values")]


def test_reference_cases_cover_the_semantics(reference):
    manifest, _ = reference
    assert len(manifest) == 12
    assert {entry["update_steps"] for entry in manifest} == {0, 1, 3}
    assert {entry["unit_norm_stored"] for entry in manifest} == {True, False}


@pytest.mark.parametrize("index", range(12))
def test_reproduces_reference_case(reference, index):
    manifest, arrays = reference
    entry = manifest[index]
    assert entry["case"] == index
    stored, queries, values = _case(arrays, index)
    assert stored.dtype == torch.float64
    association, retrieved = retrieve(
        stored, queries, values, beta=entry["beta"], update_steps=entry["update_steps"]
    )
    assert association.dtype == retrieved.dtype == torch.float64
    expected_association = torch.from_numpy(arrays[f"case{index}_association"])
    expected_retrieved = torch.from_numpy(arrays[f"case{index}_retrieved"])
    assert association.shape == (entry["queries"], entry["stored"])
    assert retrieved.shape == (entry["queries"], entry["classes"])
    torch.testing.assert_close(association, expected_association, rtol=0, atol=1e-8)
    torch.testing.assert_close(retrieved, expected_retrieved, rtol=0, atol=1e-8)


def test_update_steps_change_the_answer(reference):
    # Guards the test above against an implementation that ignores update_steps.
    manifest, arrays = reference
    entry = next(e for e in manifest if e["update_steps"] == 3 and e["queries"] > 1)
    stored, queries, values = _case(arrays, entry["case"])
    without, _ = retrieve(stored, queries, values, beta=entry["beta"], update_steps=0)
    expected = torch.from_numpy(arrays[f"case{entry['case']}_association"])
    assert (without - expected).abs().max() > 1e-3


def test_batch_equals_one_query_at_a_time(reference):
    manifest, arrays = reference
    entry = manifest[0]
    stored, queries, values = _case(arrays, 0)
    batch_association, batch_retrieved = retrieve(stored, queries, values, beta=entry["beta"], update_steps=3)
    for row in range(0, len(queries), 17):
        association, retrieved = retrieve(
            stored, queries[row : row + 1], values, beta=entry["beta"], update_steps=3
        )
        torch.testing.assert_close(association[0], batch_association[row], rtol=0, atol=1e-12)
        torch.testing.assert_close(retrieved[0], batch_retrieved[row], rtol=0, atol=1e-12)


def test_bias_is_a_log_weight_per_stored_pattern():
    generator = torch.Generator().manual_seed(0)
    stored = torch.randn(6, 4, generator=generator, dtype=torch.float64)
    queries = torch.randn(3, 4, generator=generator, dtype=torch.float64)
    values = torch.eye(2, dtype=torch.float64)[torch.tensor([0, 0, 0, 0, 1, 1])]
    plain, _ = retrieve(stored, queries, values, beta=2.0)
    zero, _ = retrieve(stored, queries, values, beta=2.0, bias=torch.zeros(6, dtype=torch.float64))
    torch.testing.assert_close(zero, plain, rtol=0, atol=0)
    weights = torch.tensor([1.0, 1.0, 2.0, 1.0, 5.0, 1.0], dtype=torch.float64)
    biased, _ = retrieve(stored, queries, values, beta=2.0, bias=weights.log())
    expected = plain * weights
    torch.testing.assert_close(biased, expected / expected.sum(dim=1, keepdim=True), rtol=0, atol=1e-12)


def test_beta_may_be_a_tensor_that_gets_gradients():
    generator = torch.Generator().manual_seed(1)
    stored = torch.randn(5, 3, generator=generator)
    queries = torch.randn(2, 3, generator=generator)
    values = torch.eye(2)[torch.tensor([0, 1, 0, 1, 1])]
    beta = torch.tensor(1.5, requires_grad=True)
    _, retrieved = retrieve(stored, queries, values, beta=beta, update_steps=1)
    retrieved[:, 1].sum().backward()
    assert beta.grad is not None and torch.isfinite(beta.grad) and beta.grad != 0
    _, as_float = retrieve(stored, queries, values, beta=1.5, update_steps=1)
    torch.testing.assert_close(retrieved.detach(), as_float)


@pytest.mark.parametrize(
    ("stored", "queries", "values", "bias", "steps", "message"),
    [
        ((4, 3), (2, 5), (4, 2), None, 0, "do not match"),
        ((4, 3), (2, 3), (5, 2), None, 0, "do not match"),
        ((4, 3), (3,), (4, 2), None, 0, "expected stored"),
        ((4, 3), (2, 3), (4, 2), (3,), 0, "bias must have shape"),
        ((4, 3), (2, 3), (4, 2), None, -1, "update_steps"),
    ],
)
def test_bad_shapes_are_refused(stored, queries, values, bias, steps, message):
    with pytest.raises(ValueError, match=message):
        retrieve(
            torch.zeros(stored),
            torch.zeros(queries),
            torch.zeros(values),
            beta=1.0,
            update_steps=steps,
            bias=None if bias is None else torch.zeros(bias),
        )
