"""The hopfield backend: the contract, accuracy of both modes, balancing, scoring, config, registry."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

import fir_memory
from fir_memory import ConfigError, PhobiaDataset, create
from fir_memory.testing import parametrize_backend_checks
from fir_memory_hopfield import HopfieldConfig, HopfieldMemory, retrieve

# -- the backend contract (shape, range, seeds, global RNG, checkpoints, bad input, accuracy) ---------


@parametrize_backend_checks(
    "hopfield",
    configs=[
        {},  # trained
        {"mode": "static", "focus_sigma": 1.0},
        {"projection": "separate", "update_steps": 1, "episodes": 20},
        {"encoder": "vector", "episodes": 30, "projection_dim": 4},
    ],
)
def test_the_backend_keeps_the_contract(check):
    check()  # one test per config and contract point: hopfield-create ... hopfield[encoder=vector,...]-clear


# -- the acceptance figures ---------------------------------------------------------------


def test_trained_mode_is_the_default_and_clears_090_without_focus(trained):
    memory, report = trained
    assert memory.config.mode == "trained"
    assert memory.config.focus_sigma is None
    assert report.shots == 64 and report.heldout_size == 512
    assert report.heldout_accuracy >= 0.90
    assert report.balanced_accuracy >= 0.90


def test_static_mode_with_focus_clears_095(static_focus):
    memory, report = static_focus
    assert list(memory.parameters()) == []
    assert report.heldout_accuracy >= 0.95


def test_training_is_what_lifts_the_plain_encoder(phobia, trained):
    # Same data, same plain one-hot: store-and-retrieve alone is dominated by the room layout.
    train, heldout = phobia
    static = create("hopfield", mode="static").fit(train, seed=0, heldout=heldout)
    assert static.heldout_accuracy < 0.85
    assert trained[1].heldout_accuracy - static.heldout_accuracy > 0.1


def test_trained_projection_learns_to_look_at_the_front_cell(trained):
    memory, _ = trained
    weight = memory.query_projection.weight.detach()  # (D, 7 * 7 * 11)
    per_cell = weight.pow(2).sum(dim=0).view(7, 7, -1).sum(dim=2)  # [x, y]
    share = per_cell / per_cell.sum()
    assert share.argmax() == 3 * 7 + 5  # the cell in front of the agent, image[3, 5]
    assert share[3, 5] > 0.25  # against 1/49 for an even spread


def test_report_details_and_history(trained, static_focus):
    _, report = trained
    assert report.details["mode"] == "trained"
    assert report.details["stored_patterns"] == 128
    assert report.details["episodes_run"] == 400
    assert report.details["beta"] > 0
    assert len(report.history) == 40 and report.history[-1]["episode"] == 400
    _, static = static_focus
    assert static.details == {"mode": "static", "beta": 8.0, "stored_patterns": 128}
    assert static.history == []


# -- class balancing ------------------------------------------------------------------------


def test_balancing_keeps_few_avoid_patterns_from_being_drowned(phobia):
    train, heldout = phobia
    avoid = np.flatnonzero(heldout.labels == 1)[:5]
    other = np.flatnonzero(heldout.labels == 0)[:100]
    lopsided = heldout.subset(np.concatenate([avoid, other]))
    queries = train.subset(train.labels == 1)
    others = train.subset(train.labels == 0)
    fear = {}
    for balance in ("prior", "none"):
        memory = create("hopfield", mode="static", focus_sigma=1.0, balance=balance)
        memory.fit(lopsided, seed=0, heldout=train)
        fear[balance] = memory.fear_of(queries.obs)
        if balance == "prior":
            assert (memory.fear_of(others.obs) < 0.5).mean() >= 0.95
    assert (fear["prior"] >= 0.5).mean() >= 0.95
    assert fear["prior"].mean() - fear["none"].mean() > 0.2


def test_balanced_fear_compares_the_mean_kernel_mass_of_each_class():
    # 2 avoid and 6 other stored vectors; fear must not depend on how many there are of each.
    generator = torch.Generator().manual_seed(3)
    avoid = torch.randn(2, 5, generator=generator)
    other = torch.randn(6, 5, generator=generator)
    obs = torch.cat([other, avoid]).numpy()
    labels = np.array([0] * 6 + [1] * 2)
    data = PhobiaDataset(obs, labels)
    queries = torch.randn(4, 5, generator=generator)
    memory = create("hopfield", encoder="vector", mode="static", beta=2.0, standardize=False)
    memory.fit(data, seed=0, heldout=data)  # the vectors as they are, as in the hand computation
    unit = torch.nn.functional.normalize
    kernel = torch.exp(2.0 * unit(queries, dim=1) @ unit(torch.from_numpy(obs), dim=1).T).double()
    mass_avoid, mass_other = kernel[:, 6:].mean(dim=1), kernel[:, :6].mean(dim=1)
    expected = (mass_avoid / (mass_avoid + mass_other)).numpy()
    np.testing.assert_allclose(memory.fear(queries.numpy()), expected, rtol=0, atol=1e-5)
    # Writing the avoid patterns three times over leaves the balanced fear as it was.
    tripled = PhobiaDataset(np.concatenate([obs, obs[6:], obs[6:]]), np.concatenate([labels, [1] * 4]))
    again = create("hopfield", encoder="vector", mode="static", beta=2.0, standardize=False)
    again.fit(tripled, seed=0, heldout=data)
    np.testing.assert_allclose(again.fear(queries.numpy()), expected, rtol=0, atol=1e-5)


# -- scoring --------------------------------------------------------------------------------


def fitted(config: dict, phobia, trained):
    """The shared trained memory for an empty config, else a fresh one fitted with it."""
    if not config:
        return trained[0]
    memory = create("hopfield", **config)
    memory.fit(phobia[0], seed=0, heldout=phobia[1])
    return memory


@pytest.mark.parametrize(
    "config",
    [
        {},
        {"mode": "static"},
        {"normalize": False, "mode": "static", "beta": 0.2},
        {"update_steps": 2, "episodes": 20},
        {"projection": "separate", "episodes": 20},
        {"balance": "none", "episodes": 20},
    ],
    ids=["trained", "static", "unnormalised", "update-steps", "separate", "unbalanced"],
)
def test_score_is_the_retrieval_of_the_stored_patterns(phobia, trained, config):
    heldout = phobia[1]
    memory = fitted(config, phobia, trained)
    batch, _ = memory.encoder.batch(heldout.obs[:40])
    features = memory.encoder.encode(batch)
    with torch.no_grad():
        values = torch.stack([1 - memory.avoid, memory.avoid], dim=1)
        _, retrieved = retrieve(
            memory.stored_patterns.double(),
            memory.queries(features).double(),
            values.double(),
            beta=memory.beta,
            update_steps=memory.config.update_steps,
            bias=memory.bias.double(),
        )
    np.testing.assert_allclose(memory.fear(heldout.obs[:40]), retrieved[:, 1].numpy(), rtol=0, atol=1e-5)


def test_stored_keys_are_precomputed_and_scaled_by_beta(trained):
    memory, _ = trained
    assert memory.keys_t.shape == (64, 128)
    norms = memory.stored_patterns.norm(dim=1)
    torch.testing.assert_close(norms, torch.ones(128), rtol=0, atol=1e-5)
    assert math.isclose(memory.keys_t.norm(dim=0)[0].item(), memory.beta, rel_tol=1e-5)


def test_a_zero_query_gives_a_finite_fear():
    data = PhobiaDataset(np.eye(4, dtype=np.float32), np.array([0, 1, 0, 1]))
    memory = create("hopfield", encoder="vector", mode="static")
    memory.fit(data, seed=0, heldout=data)
    assert memory.fear(np.zeros(4, dtype=np.float32)) == pytest.approx(0.5)


def test_vector_encoder_memory_learns_blobs():
    generator = np.random.default_rng(0)
    obs = np.concatenate([generator.normal(1.0, 1.0, (20, 6)), generator.normal(-1.0, 1.0, (20, 6))])
    data = PhobiaDataset(obs.astype(np.float32), np.array([1] * 20 + [0] * 20))
    memory = create("hopfield", encoder="vector", episodes=30, projection_dim=4)
    report = memory.fit(data, seed=0, holdout=0.2)
    assert report.heldout_size == 8 and report.heldout_accuracy >= 0.85
    assert memory.encoder.feature_dim == 6 and memory.keys_t.shape == (4, 32)


# -- config ---------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("values", "field"),
    [
        ({"beta": 0.0}, "beta"),
        ({"beta": -1.0}, "beta"),
        ({"beta": math.inf}, "beta"),
        ({"beta": "8"}, "beta"),
        ({"projection_dim": 0}, "projection_dim"),
        ({"update_steps": -1}, "update_steps"),
        ({"update_steps": 1.5}, "update_steps"),
        ({"mode": "learned"}, "mode"),
        ({"projection": "tied"}, "projection"),
        ({"balance": "reweight"}, "balance"),
        ({"normalize": 1}, "normalize"),
        ({"projection": "none", "learn_beta": False}, "mode"),
        ({"weight_decay": -0.1}, "weight_decay"),
        ({"episodes": -1}, "episodes"),
        ({"focus_sigma": 0.0}, "focus_sigma"),
        ({"temperature": 1.0}, "temperature"),
    ],
)
def test_bad_config_names_the_field(values, field):
    with pytest.raises(ConfigError) as caught:
        create("hopfield", **values)
    assert caught.value.field == field
    assert field in str(caught.value)


def test_static_mode_learns_nothing_whatever_the_training_fields_say(phobia):
    train, heldout = phobia
    memory = create("hopfield", mode="static", projection="separate", learn_beta=True, beta=3.0)
    report = memory.fit(train, seed=0, heldout=heldout)
    assert list(memory.parameters()) == []
    assert memory.query_projection is None and memory.beta == 3.0
    assert report.history == [] and "episodes_run" not in report.details


def test_fixed_beta_stays_fixed_while_the_projection_learns(phobia):
    train, heldout = phobia
    memory = create("hopfield", learn_beta=False, beta=5.0, episodes=20)
    memory.fit(train, seed=0, heldout=heldout)
    assert memory.beta == 5.0
    assert [name for name, _ in memory.named_parameters()] == ["query_projection.weight"]


def test_learned_beta_alone_is_a_trained_mode(phobia):
    train, heldout = phobia
    memory = create("hopfield", projection="none", beta=2.0, episodes=30, weight_decay=0.0)
    memory.fit(train, seed=0, heldout=heldout)
    assert [name for name, _ in memory.named_parameters()] == ["log_beta_scale"]
    assert memory.beta > 0 and memory.beta != 2.0


def test_defaults():
    config = HopfieldConfig()
    assert (config.mode, config.projection, config.balance, config.update_steps) == (
        "trained",
        "shared",
        "prior",
        0,
    )
    assert config.weight_decay == 1e-2  # the plugin's default, not the shared loop's 0


# -- registry -------------------------------------------------------------------------------


def test_entry_point_is_discovered():
    records = {info.name: info for info in fir_memory.list_backends()}
    assert records["hopfield"].distribution == "fir-memory-hopfield"
    assert records["hopfield"].value == "fir_memory_hopfield.memory:HopfieldMemory"
    memory = create("hopfield")
    assert type(memory) is HopfieldMemory and memory.name == "hopfield"


def test_write_stores_more_patterns_with_the_learned_projection(phobia):
    train, heldout = phobia
    memory = fir_memory.create("hopfield")
    memory.fit(train, seed=0, heldout=heldout)
    projection = memory.query_projection.weight.detach().clone()
    before = memory.fear(heldout.obs)
    memory.write(heldout)
    assert memory.keys_t.shape[1] == len(heldout)
    assert torch.equal(memory.query_projection.weight, projection)
    memory.write(train)
    assert np.array_equal(memory.fear(heldout.obs), before)  # writing the same examples again
