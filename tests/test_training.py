"""The shared few-shot training loop, on a small prototype network."""

import torch

from fir_memory.memory import Examples
from fir_memory.training import EpisodicConfig, fear_loss, sample_episode, train_episodes


def test_episodes_are_balanced_and_disjoint():
    labels = torch.tensor([0] * 30 + [1] * 10)
    support, query = sample_episode(labels, query_per_class=4, support_per_class=None)
    assert set(support.tolist()).isdisjoint(query.tolist())
    assert (labels[query] == 1).sum() == 4 and (labels[query] == 0).sum() == 4
    assert len(support) == 32
    support, _ = sample_episode(labels, query_per_class=4, support_per_class=3)
    assert (labels[support] == 1).sum() == 3 and (labels[support] == 0).sum() == 3


def test_a_tiny_class_still_leaves_support():
    labels = torch.tensor([0] * 10 + [1] * 2)
    support, query = sample_episode(labels, query_per_class=8, support_per_class=None)
    assert (labels[query] == 1).sum() == 1 and (labels[support] == 1).sum() == 1


def test_fear_loss_is_binary_cross_entropy():
    fear = torch.tensor([0.9, 0.2])
    expected = -(torch.log(torch.tensor(0.9)) + torch.log(torch.tensor(0.8))) / 2
    assert torch.isclose(fear_loss(fear, torch.tensor([1, 0])), expected)


def test_fear_loss_gives_a_rare_class_half_the_weight():
    fear = torch.tensor([0.9, 0.2, 0.3, 0.4, 0.1])
    labels = torch.tensor([1, 0, 0, 0, 0])
    avoid = -torch.log(torch.tensor(0.9))
    other = -torch.log(1 - fear[1:]).mean()
    assert torch.isclose(fear_loss(fear, labels), (avoid + other) / 2)
    assert torch.isclose(fear_loss(fear[1:], labels[1:]), other)


def make_problem(n: int, seed: int) -> Examples:
    """Label = sign of feature 0; features 1..19 are louder noise, so raw distances mislead."""
    generator = torch.Generator().manual_seed(seed)
    labels = torch.randint(0, 2, (n,), generator=generator)
    features = torch.randn(n, 20, generator=generator) * 3.0
    features[:, 0] = (labels * 2 - 1) * 1.0 + 0.1 * torch.randn(n, generator=generator)
    return Examples(features, labels)


class Prototypes(torch.nn.Module):
    def __init__(self) -> None:
        super().__init__()
        self.projection = torch.nn.Linear(20, 4)

    def forward(self, support_x, support_y, query_x):
        support, query = self.projection(support_x), self.projection(query_x)
        centres = torch.stack([support[support_y == c].mean(0) for c in (0, 1)])
        return (-(torch.cdist(query, centres) ** 2)).softmax(dim=1)[:, 1]


def test_training_learns_what_the_raw_features_hide():
    torch.manual_seed(0)
    model = Prototypes()
    train, heldout = make_problem(128, 1), make_problem(256, 2)
    config = EpisodicConfig(encoder="vector", episodes=150, eval_every=25, learning_rate=1e-2)
    untrained = train_episodes(model, model.parameters(), train, heldout, EpisodicConfig(episodes=0))
    result = train_episodes(model, model.parameters(), train, heldout, config)
    assert untrained.heldout_accuracy < 0.8
    assert result.heldout_accuracy > 0.95
    assert result.episodes_run == 150 and not result.reached_target
    assert [entry["episode"] for entry in result.history] == [25, 50, 75, 100, 125, 150]
    assert result.history[-1]["loss"] < result.history[0]["loss"]


def test_a_target_accuracy_stops_training_once_reached():
    torch.manual_seed(0)
    model = Prototypes()
    train, heldout = make_problem(128, 1), make_problem(256, 2)
    config = EpisodicConfig(episodes=400, eval_every=1, learning_rate=1e-2, target_accuracy=0.85)
    result = train_episodes(model, model.parameters(), train, heldout, config)
    assert result.reached_target and result.episodes_run < 400
    assert 0.85 <= result.heldout_accuracy < 0.95


def test_training_is_deterministic_under_a_seed():
    def run():
        torch.manual_seed(3)
        model = Prototypes()
        train_episodes(
            model, model.parameters(), make_problem(64, 1), make_problem(64, 2), EpisodicConfig(episodes=20)
        )
        return model.projection.weight.detach().clone()

    assert torch.equal(run(), run())
