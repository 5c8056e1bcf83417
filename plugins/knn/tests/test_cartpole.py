"""Dense observations: the kNN memory judges danger in CartPole states (encoder="vector").

The task (:mod:`fir_memory.cartpole`, fixture ``cartpole_danger``): states a random
policy visits in gymnasium's CartPole-v1, labelled avoid when ``|angle| > 0.12`` or
``|x| > 2``; per seed 64 shots per class to fit on, 256 per class of other episodes
held out.
"""

import numpy as np

import fir_memory


def test_reaches_090_held_out_accuracy_on_cartpole_danger(cartpole_danger):
    """Mean held-out accuracy of at least 0.90 over seeds 0-2, none below 0.85.

    This was one case of the core suite's every-backend test; it lives in this plugin's
    suite because it tests what this backend learns, and the core suite must stand alone:
    it cannot know which backends are installed, and training each of them made it slow.
    """
    accuracies = []
    for seed, (train, heldout) in cartpole_danger.items():
        memory = fir_memory.create("knn", encoder="vector")
        accuracies.append(memory.fit(train, heldout=heldout, seed=seed).heldout_accuracy)
    assert np.mean(accuracies) >= 0.90, accuracies
    assert min(accuracies) >= 0.85, accuracies
