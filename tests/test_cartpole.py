"""Dense observations: every installed backend judges danger in CartPole states (encoder="vector").

The task (:mod:`fir_memory.cartpole`): states a random policy visits in
gymnasium's CartPole-v1, labelled avoid when ``|angle| > 0.12`` or ``|x| > 2``;
64 shots per class to fit on, 256 per class of other episodes held out.
"""

import numpy as np
import pytest

import fir_memory
from fir_memory.cartpole import ANGLE_LIMIT, cartpole_states, danger_labels, danger_pair
from fir_memory.registry import backend_names

SEEDS = (0, 1, 2)
LEARNED = [name for name in backend_names() if name != "oracle"]


@pytest.fixture(scope="module")
def pairs():
    return {seed: danger_pair(64, 256, seed=seed) for seed in SEEDS}


def test_the_task_is_balanced_labelled_by_the_rule_and_deterministic(pairs):
    train, heldout = pairs[0]
    assert train.obs.shape == (128, 4) and heldout.obs.shape == (512, 4)
    assert train.counts == {"avoid": 64, "other": 64} and heldout.counts == {"avoid": 256, "other": 256}
    np.testing.assert_array_equal(danger_labels(train.obs), train.labels)
    assert (np.abs(train.obs[train.labels == 0, 2]) <= ANGLE_LIMIT).all()
    again, _ = danger_pair(64, 256, seed=0)
    np.testing.assert_array_equal(again.obs, train.obs)
    assert not np.isin(train.obs[:, 0], heldout.obs[:, 0]).any()  # other episodes
    assert cartpole_states(10, seed=0).dtype == np.float32


@pytest.mark.parametrize("name", LEARNED)
def test_every_backend_reaches_090_held_out_accuracy_on_cartpole_danger(name, pairs):
    accuracies = []
    for seed in SEEDS:
        train, heldout = pairs[seed]
        memory = fir_memory.create(name, encoder="vector")
        accuracies.append(memory.fit(train, heldout=heldout, seed=seed).heldout_accuracy)
    assert np.mean(accuracies) >= 0.90, accuracies
    assert min(accuracies) >= 0.85, accuracies


def test_the_comparison_command_prints_a_table(capsys):
    from fir_memory.cartpole import main

    main(["--backends", "knn,knn[k=1]", "--seeds", "0"])
    lines = capsys.readouterr().out.splitlines()
    assert lines[0].startswith("| backend | held-out accuracy, seeds 0 |")
    assert [line.split(" | ")[0] for line in lines[2:]] == ["| knn", "| knn[k=1]"]
