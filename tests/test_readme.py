"""The README's examples run as written (with a smaller training budget)."""

import re
from pathlib import Path

import fir_memory

README = Path(__file__).resolve().parents[1] / "README.md"


def python_blocks() -> list[str]:
    return re.findall(r"```python\n(.*?)```", README.read_text(), flags=re.S)


def test_the_training_example_runs():
    block = next(b for b in python_blocks() if "model.learn" in b)
    namespace: dict = {}
    block = block.replace("total_timesteps=20_000", "total_timesteps=64")
    block = block.replace(
        "n_steps=250, batch_size=200, seed=0, verbose=0)",
        "n_steps=8, batch_size=64, n_epochs=1, seed=0, verbose=0)",
    )
    exec(block, namespace)
    assert namespace["model"].num_timesteps >= 64
    assert namespace["memory"].fitted


def test_the_third_party_backend_example_works(phobia_pair):
    block = next(b for b in python_blocks() if "class CentroidMemory" in b)
    namespace: dict = {}
    exec(block, namespace)
    fir_memory.register_backend("readme-centroid", namespace["CentroidMemory"], override=True)
    try:
        memory = fir_memory.create("readme-centroid", temperature=0.5)
        report = memory.fit(phobia_pair[0], heldout=phobia_pair[1])
        assert report.heldout_accuracy > 0.55
    finally:
        fir_memory.registry.unregister_backend("readme-centroid")


def test_the_third_party_backend_keeps_the_contract_as_the_readme_shows():
    from fir_memory.testing import check_backend

    block = next(b for b in python_blocks() if "class CentroidMemory" in b)
    assert "from fir_memory.backend import" in block  # the kit, not the core's inner modules
    namespace: dict = {}
    exec(block, namespace)
    test_block = next(b for b in python_blocks() if "check_backend(" in b)
    assert 'check_backend("centroid")' in test_block
    check_backend(namespace["CentroidMemory"])
    check_backend(namespace["CentroidMemory"], temperature=0.5)
