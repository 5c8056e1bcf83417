"""The memory primitives against hand-computed values, and the batched writes against the loop."""

from __future__ import annotations

import math

import pytest
import torch
from torch.testing import assert_close

from fir_memory_nam.primitives import read, unit, write, write_parallel, write_sequence


def test_write_into_empty_memory_adds_the_scaled_outer_product() -> None:
    memory = torch.zeros(2, 3)
    # The key is normalised: (0, 2, 0) -> (0, 1, 0).
    new = write(memory, torch.tensor([0.0, 2.0, 0.0]), torch.tensor([1.0, -2.0]), p_w=0.5)
    assert torch.equal(new, torch.tensor([[0.0, 0.5, 0.0], [0.0, -1.0, 0.0]]))
    assert torch.equal(memory, torch.zeros(2, 3)), "write must not modify its input"


def test_erase_removes_the_content_under_the_key() -> None:
    memory = torch.tensor([[2.0, 0.0], [1.0, 3.0]])
    key = torch.tensor([1.0, 1.0])  # unit key (1, 1) / sqrt 2
    # M k = (sqrt 2, 4 / sqrt 2); (M k) k^T = [[1, 1], [2, 2]].
    erased = write(memory, key, torch.zeros(2), p_w=0.0, p_e=1.0)
    assert_close(erased, torch.tensor([[1.0, -1.0], [-1.0, 1.0]]))
    assert_close(read(erased, key.unsqueeze(0)), torch.zeros(1, 2), atol=1e-6, rtol=0)
    half = write(memory, key, torch.zeros(2), p_w=0.0, p_e=0.5)
    assert_close(half, torch.tensor([[1.5, -0.5], [0.0, 2.0]]))


def test_full_erase_along_an_axis_key_zeroes_exactly_that_column() -> None:
    memory = torch.tensor([[1.0, 2.0, 3.0], [4.0, 5.0, 6.0]])
    erased = write(memory, torch.tensor([0.0, 1.0, 0.0]), torch.zeros(2), p_w=0.0, p_e=1.0)
    assert torch.equal(erased, torch.tensor([[1.0, 0.0, 3.0], [4.0, 0.0, 6.0]]))


def test_read_uses_a_unit_query() -> None:
    memory = torch.tensor([[1.0, 2.0], [3.0, 4.0]])
    # q = (3, 4) / 5 = (0.6, 0.8): r = (0.6 + 1.6, 1.8 + 3.2).
    assert_close(read(memory, torch.tensor([[3.0, 4.0]])), torch.tensor([[2.2, 5.0]]))


def test_writing_a_key_twice_with_erase_gives_the_second_value_back_exactly() -> None:
    key = torch.tensor([0.5, 0.5, 0.5, 0.5])  # unit norm, every product exact in float32
    first, second = torch.tensor([1.0, 0.0, 2.0]), torch.tensor([0.25, -3.0, 1.0])
    memory = write(torch.zeros(3, 4), key, first, p_w=1.0, p_e=1.0)
    assert torch.equal(read(memory, key.unsqueeze(0))[0], first)
    memory = write(memory, key, second, p_w=1.0, p_e=1.0)
    assert torch.equal(read(memory, key.unsqueeze(0))[0], second)
    # Without erase the two values add up instead.
    added = write(write(torch.zeros(3, 4), key, first), key, second)
    assert torch.equal(read(added, key.unsqueeze(0))[0], first + second)


def test_write_with_erase_replaces_any_previous_content_for_a_random_key() -> None:
    generator = torch.Generator().manual_seed(0)
    memory = torch.randn(3, 5, generator=generator, dtype=torch.float64)
    key = torch.randn(5, generator=generator, dtype=torch.float64)
    value = torch.randn(3, generator=generator, dtype=torch.float64)
    assert not torch.allclose(read(memory, key.unsqueeze(0))[0], value)
    memory = write(memory, key, value, p_w=1.0, p_e=1.0)
    assert_close(read(memory, key.unsqueeze(0))[0], value, atol=1e-12, rtol=0)


def test_erase_leaves_orthogonal_keys_alone() -> None:
    first, second = torch.tensor([1.0, 0.0, 0.0]), torch.tensor([0.0, 0.6, 0.8])
    memory = write(torch.zeros(2, 3), first, torch.tensor([1.0, 0.0]), p_e=1.0)
    memory = write(memory, second, torch.tensor([0.0, 1.0]), p_e=1.0)
    assert_close(read(memory, torch.stack([first, second])), torch.eye(2))


def test_a_zero_key_writes_nothing() -> None:
    memory = torch.tensor([[1.0, 2.0]])
    assert torch.equal(write(memory, torch.zeros(2), torch.tensor([5.0]), p_e=1.0), memory)


def test_unit_normalises_the_last_axis() -> None:
    x = torch.tensor([[3.0, 4.0], [0.0, 0.0]])
    assert torch.equal(unit(x), torch.tensor([[0.6, 0.8], [0.0, 0.0]]))


def test_write_is_batched_over_leading_memories() -> None:
    generator = torch.Generator().manual_seed(1)
    memory = torch.randn(4, 2, 3, generator=generator)
    keys = torch.randn(4, 3, generator=generator)
    values = torch.randn(4, 2, generator=generator)
    p_e = torch.tensor([0.0, 0.3, 0.7, 1.0])
    batched = write(memory, keys, values, 0.5, p_e)
    one_by_one = torch.stack([write(memory[i], keys[i], values[i], 0.5, float(p_e[i])) for i in range(4)])
    assert_close(batched, one_by_one)


def _random_writes(n: int, generator: torch.Generator, dtype: torch.dtype = torch.float64):
    memory = torch.randn(3, 2, 6, generator=generator, dtype=dtype)
    keys = torch.randn(3, n, 6, generator=generator, dtype=dtype)
    values = torch.randn(3, n, 2, generator=generator, dtype=dtype)
    return memory, keys, values


@pytest.mark.parametrize("p_e", [0.0, 0.5, 1.0, "per-write"])
def test_parallel_write_equals_the_sequential_recurrence(p_e: float | str) -> None:
    generator = torch.Generator().manual_seed(2)
    memory, keys, values = _random_writes(40, generator)
    p_w = torch.rand(3, 40, generator=generator, dtype=torch.float64)
    erase = torch.rand(3, 40, generator=generator, dtype=torch.float64) if p_e == "per-write" else p_e
    sequential = write_sequence(memory, keys, values, p_w, erase)
    parallel = write_parallel(memory, keys, values, p_w, erase)
    assert_close(parallel, sequential, atol=1e-12, rtol=1e-12)
    if p_e != 0.0:  # erase makes the order matter, so the check above is not vacuous
        flipped = write_sequence(memory, keys.flip(-2), values.flip(-2), p_w.flip(-1), erase)
        assert not torch.allclose(flipped, sequential)


def test_parallel_write_is_close_to_the_loop_in_float32_with_correlated_keys() -> None:
    # Keys like the phobia data's: one large shared component, 128 writes.
    generator = torch.Generator().manual_seed(3)
    keys = torch.randn(128, 64, generator=generator) + 3.0
    values = torch.nn.functional.one_hot(torch.randint(0, 2, (128,), generator=generator), 2).float()
    sequential = write_sequence(torch.zeros(2, 64), keys, values, 1.0, 1.0)
    parallel = write_parallel(torch.zeros(2, 64), keys, values, 1.0, 1.0)
    assert_close(parallel, sequential, atol=1e-4, rtol=1e-4)


def test_parallel_write_without_erase_is_the_sum_of_outer_products() -> None:
    keys = torch.tensor([[2.0, 0.0], [0.0, 1.0], [1.0, 1.0]])
    values = torch.tensor([[1.0], [2.0], [3.0]])
    s = 3.0 / math.sqrt(2.0)
    expected = torch.tensor([[1.0 + s, 2.0 + s]])
    assert_close(write_parallel(torch.zeros(1, 2), keys, values), expected)


def test_parallel_write_has_the_gradients_of_the_loop() -> None:
    generator = torch.Generator().manual_seed(4)
    memory, keys, values = _random_writes(12, generator)
    weights = torch.randn(3, 2, 6, generator=generator, dtype=torch.float64)
    grads = []
    for writer in (write_sequence, write_parallel):
        k = keys.clone().requires_grad_(True)
        (writer(memory, k, values, 0.9, 0.8) * weights).sum().backward()
        grads.append(k.grad)
    assert_close(grads[1], grads[0], atol=1e-10, rtol=1e-10)


def test_parallel_writes_in_several_blocks_equal_the_loop(monkeypatch):
    from fir_memory_nam import primitives

    monkeypatch.setattr(primitives, "BLOCK", 4)
    generator = torch.Generator().manual_seed(5)
    keys = torch.randn(11, 6, generator=generator, dtype=torch.float64)
    values = torch.randn(11, 2, generator=generator, dtype=torch.float64)
    p_e = torch.rand(11, generator=generator, dtype=torch.float64)
    start = torch.randn(2, 6, generator=generator, dtype=torch.float64)
    expected = primitives.write_sequence(start, keys, values, 0.7, p_e)
    torch.testing.assert_close(
        primitives.write_parallel(start, keys, values, 0.7, p_e), expected, rtol=1e-12, atol=1e-12
    )
