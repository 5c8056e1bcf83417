"""The NAM backend: accuracy, the folded score, class balancing, determinism."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from torch.testing import assert_close

import fir_memory
from fir_memory import metrics
from fir_memory.dataset import AVOID, OTHER, PhobiaDataset
from fir_memory.minigrid.collection import collect
from fir_memory_nam import NAMConfig, NAMMemory
from fir_memory_nam.memory import class_fear, write_schedule
from fir_memory_nam.primitives import read


def test_heldout_accuracy_on_empty_rooms_is_at_least_090(fitted: NAMMemory) -> None:
    report = fitted.report
    assert report.shots == 64 and report.heldout_size == 512
    assert report.heldout_accuracy >= 0.90, report
    assert report.details["episodes_run"] == NAMConfig().episodes
    details = report.details
    assert (details["examples_avoid"], details["writes_avoid"], details["writes_other"]) == (64, 64, 64)


def test_score_equals_the_unfolded_read_of_the_memory_matrix(
    fitted: NAMMemory, phobia: tuple[PhobiaDataset, PhobiaDataset]
) -> None:
    _, heldout = phobia
    features = fitted.encoder.encode(fitted.encoder.batch(heldout.obs)[0])
    with torch.no_grad():
        unfolded = fitted.read_fear(fitted.memory, fitted.class_mass, fitted.keys(features))
        folded = fitted.score(features)
    assert_close(folded, unfolded, atol=1e-5, rtol=1e-5)
    # Calibrated: sure answers are near 0 and 1, not a soft 0.3 / 0.7.
    other, avoid = folded[heldout.labels == 0], folded[heldout.labels == 1]
    assert float(other.median()) < 0.05 and float(avoid.median()) > 0.95


def test_the_erasing_memory_returns_the_label_written_last(
    fitted: NAMMemory, phobia: tuple[PhobiaDataset, PhobiaDataset]
) -> None:
    # With p_w = p_e = 1 the last write replaces whatever its key read before, so the
    # whole training set written in order reads back the last example's one-hot label,
    # while earlier examples are partly overwritten by the later ones.
    train, _ = phobia
    examples = fitted._examples(train)
    with torch.no_grad():
        keys = fitted.keys(examples.features)
        memory, _ = fitted.write_examples(keys, examples.labels)
        readout = read(memory, keys)
    expected = torch.nn.functional.one_hot(examples.labels, 2).float()
    assert_close(readout[-1], expected[-1], atol=1e-4, rtol=0)
    assert float((readout[:-10] - expected[:-10]).abs().max()) > 1e-2


def test_class_fear_weights_the_read_out_by_the_class_mass() -> None:
    readout = torch.tensor([[10.0, 1.0], [2.0, 1.0]])  # (other, avoid)
    mass = torch.tensor([100.0, 5.0])
    # Weights mean(n) / n = (52.5 / 100, 52.5 / 5) = (0.525, 10.5):
    # other 5.25 vs avoid 10.5, and 1.05 vs 10.5.
    assert_close(
        class_fear(readout, mass, 0.5, balance=True), torch.sigmoid(0.5 * torch.tensor([5.25, 9.45]))
    )
    assert_close(class_fear(readout, mass, 0.5), torch.sigmoid(0.5 * torch.tensor([-9.0, -1.0])))
    # Balanced classes leave the read-out as it is.
    even = torch.tensor([64.0, 64.0])
    assert_close(class_fear(readout, even, 0.5, balance=True), class_fear(readout, even, 0.5))


@pytest.fixture(scope="module")
def imbalanced(phobia: tuple[PhobiaDataset, PhobiaDataset]) -> PhobiaDataset:
    """5 avoid and 100 other examples of Empty rooms."""
    train, _ = phobia
    more = collect(64, seed=1)
    avoid = train.subset(np.flatnonzero(train.labels == AVOID)[:5])
    other = np.concatenate([train.obs[train.labels == OTHER], more.obs[more.labels == OTHER][:36]])
    obs = np.concatenate([avoid.obs, other])
    labels = np.array([AVOID] * 5 + [OTHER] * 100)
    order = np.random.default_rng(0).permutation(len(labels))
    return PhobiaDataset(obs[order], labels[order])


def _balanced_accuracy_of_a_rewrite(
    fitted: NAMMemory, config: NAMConfig, written: PhobiaDataset, heldout: PhobiaDataset
) -> float:
    """Held-out balanced accuracy of the trained keys with a memory of ``written``, written per ``config``."""
    memory = NAMMemory(config)
    memory.load_state_dict(fitted.state_dict())
    examples, queries = memory._examples(written), memory._examples(heldout)
    with torch.no_grad(), torch.random.fork_rng(devices=[]):
        torch.manual_seed(0)
        stored, mass = memory.memorise(memory.keys(examples.features), examples.labels)
        fear = memory.read_fear(stored, mass, memory.keys(queries.features)).numpy()
    return metrics.balanced_accuracy(fear, heldout.labels)


def test_class_counts_do_not_decide_the_answer(
    fitted: NAMMemory, imbalanced: PhobiaDataset, phobia: tuple[PhobiaDataset, PhobiaDataset]
) -> None:
    # The trained keys, a memory written with 5 avoid and 100 other examples.
    _, heldout = phobia
    assert imbalanced.counts == {"avoid": 5, "other": 100}
    accuracy = {
        (erase, balance): _balanced_accuracy_of_a_rewrite(
            fitted, NAMConfig(erase_probability=erase, balance=balance), imbalanced, heldout
        )
        for erase in (0.0, 1.0)
        for balance in ("resample", "weight", "off")
    }
    # The additive memory sums 100 "other" keys against 5 "avoid" ones: unbalanced, the
    # count decides and nothing is feared; both remedies fix it.
    assert accuracy[0.0, "off"] <= 0.6, accuracy
    assert accuracy[0.0, "resample"] >= 0.9 and accuracy[0.0, "weight"] >= 0.9, accuracy
    # The erasing memory (the default) suffers less, but resampling still helps, while
    # weighting the read-out by 20 over-corrects.
    assert accuracy[1.0, "resample"] >= 0.95, accuracy
    assert accuracy[1.0, "resample"] > accuracy[1.0, "off"], accuracy
    assert accuracy[1.0, "resample"] > accuracy[1.0, "weight"] + 0.05, accuracy


def test_resampled_writes_give_each_class_the_larger_count() -> None:
    labels = torch.tensor([1, 0, 0, 0, 0, 0, 0, 0, 1, 0])  # 2 avoid, 8 other
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(0)
        schedule = write_schedule(labels, resample=True, shuffle=True)
    assert torch.equal(torch.bincount(labels[schedule]), torch.tensor([8, 8]))
    assert torch.equal(torch.bincount(schedule, minlength=10)[labels == 0], torch.ones(8, dtype=torch.long))
    assert torch.equal(torch.bincount(schedule, minlength=10)[labels == 1], torch.tensor([4, 4]))
    odd = torch.tensor([1, 0, 0, 0, 0, 0, 0, 0, 1, 0, 1])  # 3 avoid, 8 other: written 3, 3, 2 times
    kept = write_schedule(odd, resample=True, shuffle=False)
    assert torch.equal(kept[:11], torch.arange(11))
    assert sorted(torch.bincount(kept, minlength=11)[odd == 1].tolist()) == [2, 3, 3]
    assert torch.equal(write_schedule(odd, resample=False, shuffle=False), torch.arange(11))


def test_sequential_and_parallel_writes_store_the_same_memory(fitted: NAMMemory) -> None:
    sequential = NAMMemory(NAMConfig(write_mode="sequential"))
    sequential.key.load_state_dict(fitted.key.state_dict())
    generator = torch.Generator().manual_seed(0)
    features = (torch.rand(60, fitted.encoder.feature_dim, generator=generator) < 0.1).float()
    labels = torch.randint(0, 2, (60,), generator=generator)
    with torch.no_grad():
        expected, expected_mass = fitted.write_examples(fitted.keys(features), labels)
        got, mass = sequential.write_examples(sequential.keys(features), labels)
    assert_close(got, expected, atol=1e-5, rtol=1e-5)
    assert torch.equal(mass, expected_mass)


def test_without_erase_the_memory_rows_are_the_class_sums_of_the_keys() -> None:
    memory = NAMMemory(NAMConfig(erase_probability=0.0, write_probability=0.5))
    features = torch.eye(memory.encoder.feature_dim)[:6]
    labels = torch.tensor([0, 1, 1, 0, 1, 1])
    with torch.no_grad():
        keys = memory.keys(features)
        written, mass = memory.write_examples(keys, labels)
        unit_keys = torch.nn.functional.normalize(keys, dim=1)
    assert_close(written[1], 0.5 * unit_keys[labels == 1].sum(dim=0))
    assert_close(written[0], 0.5 * unit_keys[labels == 0].sum(dim=0))
    assert torch.equal(mass, torch.tensor([1.0, 2.0]))


def test_vector_observations_work_too() -> None:
    generator = torch.Generator().manual_seed(0)
    centre = torch.randn(2, 10, generator=generator) * 3
    labels = torch.randint(0, 2, (80,), generator=generator)
    obs = centre[labels] + torch.randn(80, 10, generator=generator)
    data = PhobiaDataset(obs.numpy(), labels.numpy())
    memory = fir_memory.create("nam", encoder="vector", episodes=50, key_dim=8)
    report = memory.fit(data, seed=0, holdout=0.2)
    assert report.heldout_size == 16 and report.heldout_accuracy >= 0.9
    assert memory.fear(obs[0].numpy()) == pytest.approx(float(memory.fear(obs[:1].numpy())[0]))


def test_write_rewrites_the_memory_with_the_learned_keys(phobia):
    train, heldout = phobia
    memory = fir_memory.create("nam")
    memory.fit(train, seed=0, heldout=heldout)
    key = memory.key.weight.detach().clone()
    before = memory.fear(heldout.obs)
    memory.write(heldout, seed=1)
    assert torch.equal(memory.key.weight, key)
    assert not np.array_equal(memory.fear(heldout.obs), before)
    assert memory.accuracy(heldout) >= 0.95  # its own examples, read back
