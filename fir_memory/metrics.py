"""Classification metrics of a fear score against avoid/other labels."""

from __future__ import annotations

import numpy as np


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


def _check(fear: np.ndarray, labels: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    fear = np.asarray(fear, dtype=np.float64).reshape(-1)
    labels = np.asarray(labels).reshape(-1)
    if fear.shape != labels.shape:
        raise ValueError(f"fear has {fear.size} scores but there are {labels.size} labels")
    return fear, labels
