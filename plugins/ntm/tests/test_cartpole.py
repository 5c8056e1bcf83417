"""Dense observations: the NTM-style memory judges danger in CartPole states."""

import numpy as np

from fir_memory.testing.data import cartpole_accuracies


def test_reaches_090_held_out_accuracy_on_cartpole_danger(cartpole_danger):
    """Mean held-out accuracy of at least 0.90 over seeds 0-2, none below 0.85 (the core suite, which
    cannot know which backends are installed, trains none of them)."""
    accuracies = cartpole_accuracies("ntm", cartpole_danger)
    assert np.mean(accuracies) >= 0.90, accuracies
    assert min(accuracies) >= 0.85, accuracies
