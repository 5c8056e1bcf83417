"""Classification metrics of a fear score against avoid/other labels."""

from __future__ import annotations

import numpy as np

from fir_memory.errors import DataError


def accuracy(fear: np.ndarray, labels: np.ndarray, threshold: float = 0.5) -> float:
    """Share of examples whose thresholded fear matches the label.

    Args:
        fear: scores in [0, 1], shape (N,).
        labels: 1 for avoid, 0 for other, shape (N,).
        threshold: a score at or above it predicts avoid.

    Returns:
        Accuracy in [0, 1]; NaN for an empty set.
    """
    fear, labels = _check(fear, labels)
    if labels.size == 0:
        return float("nan")
    return float(np.mean((fear >= threshold) == (labels == 1)))


def balanced_accuracy(fear: np.ndarray, labels: np.ndarray, threshold: float = 0.5) -> float:
    """Mean of the recall on avoid and the recall on other.

    A class absent from ``labels`` is left out of the mean, so a one-class set gives
    that class's recall.

    Args:
        fear: scores in [0, 1], shape (N,).
        labels: 1 for avoid, 0 for other, shape (N,).
        threshold: a score at or above it predicts avoid.

    Returns:
        Balanced accuracy in [0, 1]; NaN for an empty set.
    """
    fear, labels = _check(fear, labels)
    predicted = fear >= threshold
    recalls = [
        float(np.mean(predicted[labels == cls] == bool(cls))) for cls in (0, 1) if np.any(labels == cls)
    ]
    return float(np.mean(recalls)) if recalls else float("nan")


def roc_auc(fear: np.ndarray, labels: np.ndarray) -> float:
    """Area under the ROC curve: the chance that a random avoid example is feared more than a random other.

    Ties count one half (the Mann-Whitney U statistic over n_avoid * n_other), so it
    does not depend on a threshold.

    Args:
        fear: scores, shape (N,).
        labels: 1 for avoid, 0 for other, shape (N,).

    Returns:
        The AUC in [0, 1]; NaN when either class is missing.
    """
    fear, labels = _check(fear, labels)
    positive, negative = fear[labels == 1], fear[labels == 0]
    if positive.size == 0 or negative.size == 0:
        return float("nan")
    ranks = _average_ranks(np.concatenate([positive, negative]))
    u = ranks[: positive.size].sum() - positive.size * (positive.size + 1) / 2
    return float(u / (positive.size * negative.size))


def _average_ranks(values: np.ndarray) -> np.ndarray:
    """1-based ranks, tied values sharing the mean of their ranks."""
    order = np.argsort(values, kind="mergesort")
    sorted_values = values[order]
    starts = np.flatnonzero(np.r_[True, sorted_values[1:] != sorted_values[:-1]])
    ends = np.r_[starts[1:], values.size]
    mean_rank = (starts + ends + 1) / 2.0  # ranks start+1 .. end, averaged
    ranks = np.empty(values.size)
    ranks[order] = np.repeat(mean_rank, ends - starts)
    return ranks


def _check(fear: np.ndarray, labels: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    fear = np.asarray(fear, dtype=np.float64).reshape(-1)
    labels = np.asarray(labels).reshape(-1)
    if fear.shape != labels.shape:
        raise DataError(f"fear has {fear.size} scores but there are {labels.size} labels")
    return fear, labels
