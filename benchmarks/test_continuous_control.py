"""Continuous control: SAC on InvertedPendulum with and without the fear reward (slow; needs MuJoCo).

A short version of ``examples/sac_inverted_pendulum.py`` (the README's comparison
runs that script with more steps and seeds): one seed, ``STEPS`` SAC steps per
condition. The figure is the falls (terminated episodes) during training with
fear over those without; below 1 means fear prevented falls.
"""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import pytest
import torch

import fir_memory

from .conftest import record

pytest.importorskip("mujoco")

STEPS = 3000
EXAMPLE = Path(__file__).resolve().parents[1] / "examples" / "sac_inverted_pendulum.py"


def load_example():
    spec = importlib.util.spec_from_file_location("sac_inverted_pendulum", EXAMPLE)
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # its dataclasses look their module up there
    assert spec.loader is not None
    spec.loader.exec_module(module)
    return module


@pytest.mark.slow
def test_fear_reduces_falls_of_sac_on_inverted_pendulum():
    example = load_example()
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        memory = fir_memory.create("knn", encoder="vector")
        report = memory.fit(example.failure_dataset(64, 0), heldout=example.failure_dataset(256, 100_000))
        plain = example.train(None, 0, STEPS, 0.1)
        feared = example.train(memory, 0, STEPS, 0.1)
    finally:
        torch.set_num_threads(threads)
    ratio = feared.falls / max(plain.falls, 1)
    note = (
        f"falls {feared.falls} with fear vs {plain.falls} without in {STEPS:,} steps; final return "
        f"{feared.final_return:.0f} vs {plain.final_return:.0f}; memory held-out accuracy "
        f"{report.heldout_accuracy:.3f}"
    )
    record("continuous control: SAC falls with fear / without (InvertedPendulum)", "knn", ratio, "< 1",
           ratio < 1, note)  # fmt: skip
    assert report.heldout_accuracy > 0.8
