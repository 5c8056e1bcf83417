"""The memory mathematics against values computed by hand on small tensors."""

from __future__ import annotations

import math

import pytest
import torch

from fir_memory_ntm import addressing


def test_cosine_similarity_by_hand():
    keys = torch.tensor([[1.0, 0.0], [1.0, 1.0]])
    memory = torch.tensor([[2.0, 0.0], [0.0, 3.0], [0.0, 0.0]])
    expected = torch.tensor([[1.0, 0.0, 0.0], [1 / math.sqrt(2), 1 / math.sqrt(2), 0.0]])
    torch.testing.assert_close(addressing.cosine_similarity(keys, memory), expected)


def test_content_weights_by_hand():
    # cos = [1, 0] with the two slots; beta = ln 3 gives softmax([ln 3, 0]) = [3/4, 1/4].
    keys = torch.tensor([[5.0, 0.0], [0.0, 1.0]])
    memory = torch.tensor([[1.0, 0.0], [0.0, 4.0]])
    strengths = torch.tensor([math.log(3.0), 0.0])
    weights = addressing.content_weights(keys, strengths, memory)
    torch.testing.assert_close(weights, torch.tensor([[0.75, 0.25], [0.5, 0.5]]))


def test_content_weights_sharpen_with_strength():
    keys = torch.tensor([[1.0, 0.2]])
    memory = torch.tensor([[1.0, 0.0], [0.0, 1.0]])
    soft = addressing.content_weights(keys, torch.tensor([1.0]), memory)
    sharp = addressing.content_weights(keys, torch.tensor([100.0]), memory)
    assert soft[0, 0] < 0.8
    assert sharp[0, 0] > 0.999


def test_masked_slots_get_no_weight():
    keys = torch.tensor([[1.0, 0.0]])
    memory = torch.tensor([[1.0, 0.0], [1.0, 0.0], [0.0, 1.0]])
    mask = torch.tensor([False, True, True])
    weights = addressing.content_weights(keys, torch.tensor([math.log(3.0)]), memory, mask)
    torch.testing.assert_close(weights, torch.tensor([[0.0, 0.75, 0.25]]))


def test_precomputed_unit_rows_give_the_same_weights():
    keys, memory = torch.randn(4, 3), torch.randn(5, 3)
    strengths = torch.rand(4) * 10
    unit = addressing.normalise_rows(memory)
    torch.testing.assert_close(
        addressing.content_weights(keys, strengths, memory, memory_unit=unit),
        addressing.content_weights(keys, strengths, memory),
    )


def test_read_by_hand():
    weights = torch.tensor([[0.75, 0.25]])
    memory = torch.tensor([[4.0, 0.0], [0.0, 8.0]])
    torch.testing.assert_close(addressing.read(weights, memory), torch.tensor([[3.0, 2.0]]))


def test_erase_add_by_hand():
    memory = torch.tensor([[1.0, 2.0], [3.0, 4.0], [5.0, 6.0]])
    weights = torch.tensor([1.0, 0.5, 0.0])
    erase = torch.tensor([1.0, 0.5])
    add = torch.tensor([10.0, 20.0])
    # slot 0: [1 * (1 - 1) + 10, 2 * (1 - 0.5) + 20]
    # slot 1: [3 * (1 - 0.5) + 5, 4 * (1 - 0.25) + 10]; slot 2 untouched
    expected = torch.tensor([[10.0, 21.0], [6.5, 13.0], [5.0, 6.0]])
    torch.testing.assert_close(addressing.erase_add(memory, weights, erase, add), expected)


def test_erase_add_leaves_its_input_alone():
    memory = torch.ones(2, 2)
    addressing.erase_add(memory, torch.tensor([1.0, 0.0]), torch.ones(2), torch.zeros(2))
    assert torch.equal(memory, torch.ones(2, 2))


def test_batched_slot_write_equals_one_hot_writes_in_turn():
    memory = torch.randn(5, 3)
    slots = torch.tensor([3, 0, 4])
    erase, add = torch.rand(3, 3), torch.randn(3, 3)
    expected = memory
    for j, slot in enumerate(slots):
        expected = addressing.erase_add(expected, torch.eye(5)[slot], erase[j], add[j])
    torch.testing.assert_close(addressing.erase_add_slots(memory, slots, erase, add), expected)


def test_batched_slot_write_refuses_repeated_slots():
    twice = torch.tensor([1, 1])
    with pytest.raises(ValueError, match="at most once"):
        addressing.erase_add_slots(torch.zeros(3, 2), twice, torch.ones(2, 2), torch.zeros(2, 2))


def test_least_used_by_hand():
    usage = torch.tensor([0.5, 0.1, 0.1, 0.9])
    assert addressing.least_used(usage).tolist() == [1]
    # ties go to the lower index, then by usage
    assert addressing.least_used(usage, 3).tolist() == [1, 2, 0]
    with pytest.raises(ValueError):
        addressing.least_used(usage, 5)


def test_decay_usage_by_hand():
    usage = torch.tensor([1.0, 0.0, 0.0])
    # write slot 1: u = 0.5 * [1, 0, 0] + [0, 1, 0] = [0.5, 1, 0]
    # write slot 2: u = 0.5 * [0.5, 1, 0] + [0, 0, 1] = [0.25, 0.5, 1]
    after = addressing.decay_usage(usage, torch.tensor([1, 2]), 0.5)
    torch.testing.assert_close(after, torch.tensor([0.25, 0.5, 1.0]))


def test_lru_allocation_cycles_through_the_slots():
    # One write at a time from an empty memory: the least-used slot is always the
    # one written longest ago, so the slots are taken in turn.
    usage = torch.zeros(3)
    chosen = []
    for _ in range(7):
        slot = addressing.least_used(usage)
        chosen.append(int(slot))
        usage = addressing.decay_usage(usage, slot, 0.9)
    assert chosen == [0, 1, 2, 0, 1, 2, 0]


def test_a_slot_written_recently_is_not_chosen():
    usage = torch.zeros(4)
    usage = addressing.decay_usage(usage, torch.tensor([2, 0, 3, 1]), 0.8)  # slot 1 last, 2 first
    assert addressing.least_used(usage, 4).tolist() == [2, 0, 3, 1]
    usage = addressing.decay_usage(usage, torch.tensor([2]), 0.8)
    assert int(addressing.least_used(usage)) == 0
