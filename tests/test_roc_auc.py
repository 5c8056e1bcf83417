"""ROC AUC against a pairwise count."""

import numpy as np
import pytest

from fir_memory.metrics import roc_auc


def pairwise(fear, labels):
    positive, negative = fear[labels == 1], fear[labels == 0]
    greater = (positive[:, None] > negative[None, :]).sum()
    wins = greater + 0.5 * (positive[:, None] == negative[None, :]).sum()
    return wins / (positive.size * negative.size)


@pytest.mark.parametrize("seed", range(5))
def test_roc_auc_is_the_share_of_avoid_other_pairs_ranked_right_ties_half(seed):
    rng = np.random.default_rng(seed)
    fear = rng.integers(0, 4, 60) / 3  # many ties
    labels = rng.integers(0, 2, 60)
    assert roc_auc(fear, labels) == pytest.approx(pairwise(fear, labels))


def test_roc_auc_extremes_and_a_missing_class():
    labels = np.array([0, 0, 1, 1])
    assert roc_auc(np.array([0.1, 0.2, 0.8, 0.9]), labels) == 1.0
    assert roc_auc(np.array([0.9, 0.8, 0.2, 0.1]), labels) == 0.0
    assert roc_auc(np.full(4, 0.5), labels) == 0.5
    assert np.isnan(roc_auc(np.array([0.1, 0.2]), np.array([1, 1])))
