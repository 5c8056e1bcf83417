"""Few-shot training over support/query episodes, shared by the learned backends.

An episode draws, from each class of the training examples, a query set and a
support set disjoint from it. The backend's ``forward(support_x, support_y,
query_x)`` writes the support set into a fresh memory and returns the fear of
each query; the loss is binary cross-entropy against the query labels, and one
Adam step follows each episode. Every ``eval_every`` episodes the memory is
scored the way it will be used: the whole training set as support, the held-out
examples as queries. Training stops after ``episodes`` episodes, or as soon as
that held-out accuracy reaches ``target_accuracy`` when one is set (the only use
made of the held-out examples). With no held-out examples the history holds no
held-out accuracy, and a target cannot be used (see
:class:`~fir_memory.episodic.EpisodicMemory`, which then takes a validation split
from the training examples).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field

import torch
from torch import Tensor, nn

from fir_memory.config import MemoryConfig, require, require_positive
from fir_memory.errors import ConfigError, DataError
from fir_memory.memory import Examples

EpisodeForward = Callable[[Tensor, Tensor, Tensor], Tensor]
"""``forward(support_features, support_labels, query_features) -> query fear (Q,) in [0, 1]``."""

_EPS = 1e-6

MAX_LEARNING_RATE = 1.0
"""The largest learning rate a config takes: Adam moves each parameter by about this much per step,
and beyond it training only diverges (a fit that diverges anyway fails, see :func:`train_episodes`)."""

MAX_WEIGHT_DECAY = 10.0
"""The largest L2 penalty a config takes: beyond it the penalty outweighs any loss of fear in [0, 1]
(binary cross-entropy), and a fit only shrinks its weights to zero."""


@dataclass
class EpisodicConfig(MemoryConfig):
    """Settings of the few-shot training loop, for backends that learn."""

    episodes: int = 400
    """Training episodes; one Adam step each."""
    query_per_class: int = 8
    """Queries drawn from each class per episode."""
    support_per_class: int | None = None
    """Support examples per class per episode; None uses all training examples not drawn as queries."""
    learning_rate: float = 3e-3
    """Adam's step size."""
    weight_decay: float = 0.0
    """Adam's L2 penalty."""
    max_grad_norm: float | None = 5.0
    """Clip the gradient's norm to this; None turns clipping off."""
    eval_every: int = 10
    """Score the held-out examples every this many episodes (for the history and the target)."""
    target_accuracy: float | None = None
    """Stop as soon as held-out accuracy reaches this; None trains for all episodes."""

    def validate(self) -> None:
        super().validate()
        require(self, "episodes", self.episodes >= 0, "an integer >= 0")
        require(self, "query_per_class", self.query_per_class >= 1, "an integer >= 1")
        if self.support_per_class is not None:
            require(self, "support_per_class", self.support_per_class >= 1, "an integer >= 1 or None")
        require_positive(self, "learning_rate", maximum=MAX_LEARNING_RATE)
        require(
            self,
            "weight_decay",
            0 <= self.weight_decay <= MAX_WEIGHT_DECAY,
            f"a number from 0 to {MAX_WEIGHT_DECAY:g}",
        )
        if self.max_grad_norm is not None:
            require_positive(self, "max_grad_norm", or_none=True)
        require(self, "eval_every", self.eval_every >= 1, "an integer >= 1")
        if self.target_accuracy is not None:
            require(self, "target_accuracy", 0 < self.target_accuracy <= 1, "a share in (0, 1] or None")


@dataclass
class TrainingResult:
    """What :func:`train_episodes` did."""

    history: list[dict[str, float]] = field(default_factory=list)
    """One entry per evaluation: episode, mean loss since the last one, query and held-out accuracy
    (the last only where there were held-out examples)."""
    episodes_run: int = 0
    """Episodes actually trained."""
    heldout_accuracy: float | None = None
    """Held-out accuracy at the last evaluation; None without held-out examples."""
    reached_target: bool = False
    """Whether training stopped because ``target_accuracy`` was reached."""

    def details(self) -> dict[str, float | int | bool | None]:
        """Figures for :attr:`FitReport.details`."""
        return {"episodes_run": self.episodes_run, "reached_target": self.reached_target}


def sample_episode(
    labels: Tensor, query_per_class: int, support_per_class: int | None
) -> tuple[Tensor, Tensor]:
    """Indices of a support set and a disjoint query set, balanced over the two classes.

    A class with fewer than ``query_per_class + 1`` examples gives half of them (at
    least one) to the queries and keeps the rest as support.

    Args:
        labels: (N,) labels of the training examples.
        query_per_class: queries per class.
        support_per_class: support examples per class; None takes all the rest.

    Returns:
        (support indices, query indices).
    """
    support, query = [], []
    for cls in (0, 1):
        members = torch.nonzero(labels == cls).flatten()
        members = members[torch.randperm(len(members), device=members.device)]
        queries = min(query_per_class, max(1, len(members) // 2))
        rest = members[queries:]
        if support_per_class is not None:
            rest = rest[:support_per_class]
        query.append(members[:queries])
        support.append(rest)
    return torch.cat(support), torch.cat(query)


def fear_loss(fear: Tensor, labels: Tensor) -> Tensor:
    """Class-balanced binary cross-entropy of fear probabilities against 0/1 labels.

    Each class present contributes the mean loss of its members with equal weight, so
    that when one class is rare (an episode of 2 avoid and 8 other queries) it still
    counts for half. On balanced queries this is the plain mean.
    """
    losses = nn.functional.binary_cross_entropy(
        fear.clamp(_EPS, 1 - _EPS), labels.to(fear.dtype), reduction="none"
    )
    avoid = labels == 1
    counts = torch.stack([(~avoid).sum(), avoid.sum()]).to(fear.dtype)
    present = (counts > 0).sum()
    weights = torch.where(avoid, 1.0 / counts[1].clamp_min(1), 1.0 / counts[0].clamp_min(1)) / present
    return (losses * weights).sum()


def train_episodes(
    forward: EpisodeForward,
    parameters: Iterable[nn.Parameter],
    train: Examples,
    heldout: Examples,
    config: EpisodicConfig,
    *,
    name: str | None = None,
    rate_field: str = "learning_rate",
) -> TrainingResult:
    """Train ``parameters`` so that ``forward`` classifies queries from a written support set.

    Args:
        forward: the backend's episode, see :data:`EpisodeForward`.
        parameters: what Adam updates.
        train: training examples (support and queries are drawn from them).
        heldout: examples used for the periodic evaluation and the target only; may be empty.
        config: loop settings.
        name: the backend's name, for the error of a fit that diverges (None: the name of the
            memory whose method ``forward`` is, if it is one).
        rate_field: the config field that set ``config.learning_rate``, for that error (a
            second phase trained at another rate names its own field).

    Returns:
        A :class:`TrainingResult`.

    Raises:
        DataError: ``config.target_accuracy`` is set but there are no held-out examples.
        ConfigError: training diverged: the fear, the loss or a parameter became NaN or infinite
            (checked every episode, the parameters at every evaluation); ``error.field`` is
            ``rate_field``, and the message suggests a smaller rate.
    """
    if config.target_accuracy is not None and len(heldout) == 0:
        raise DataError(
            "target_accuracy stops training on held-out accuracy, but no held-out examples were given"
        )
    params = [p for p in parameters if p.requires_grad]
    result = TrainingResult()
    if not params or config.episodes == 0:
        result.heldout_accuracy = _heldout_accuracy(forward, train, heldout)
        return result
    optimiser = torch.optim.Adam(params, lr=config.learning_rate, weight_decay=config.weight_decay)
    losses: list[float] = []
    hits: list[float] = []
    for episode in range(1, config.episodes + 1):
        support, query = sample_episode(train.labels, config.query_per_class, config.support_per_class)
        fear = forward(train.features[support], train.labels[support], train.features[query])
        if not bool(torch.isfinite(fear).all()):
            raise _diverged(forward, (name, rate_field), config, episode, "its fear became NaN or infinite")
        loss = fear_loss(fear, train.labels[query])
        optimiser.zero_grad()
        loss.backward()
        if config.max_grad_norm is not None:
            nn.utils.clip_grad_norm_(params, config.max_grad_norm)
        optimiser.step()
        losses.append(float(loss.detach()))
        if not math.isfinite(losses[-1]):
            raise _diverged(forward, (name, rate_field), config, episode, f"its loss became {losses[-1]}")
        hits.append(float(((fear.detach() >= 0.5) == (train.labels[query] == 1)).float().mean()))
        result.episodes_run = episode
        if episode % config.eval_every == 0 or episode == config.episodes:
            if not all(bool(torch.isfinite(p).all()) for p in params):
                raise _diverged(
                    forward, (name, rate_field), config, episode, "its parameters became NaN or infinite"
                )
            accuracy = _heldout_accuracy(forward, train, heldout)
            result.heldout_accuracy = accuracy
            entry = {"episode": float(episode), "loss": sum(losses) / len(losses)}
            entry["query_accuracy"] = sum(hits) / len(hits)
            if accuracy is not None:
                entry["heldout_accuracy"] = accuracy
            result.history.append(entry)
            losses, hits = [], []
            if (
                config.target_accuracy is not None
                and accuracy is not None
                and accuracy >= config.target_accuracy
            ):
                result.reached_target = True
                break
    return result


def _diverged(
    forward: EpisodeForward, names: tuple[str | None, str], config: EpisodicConfig, episode: int, what: str
) -> ConfigError:
    """The error of a fit whose training diverged at ``episode`` (``names``: the backend's and the rate's)."""
    name, field = names
    if name is None:
        name = getattr(getattr(forward, "__self__", None), "name", None)
    who = f"the {name} memory" if name else "the memory"
    rate = config.learning_rate
    return ConfigError(
        f"training {who} diverged at episode {episode} of {config.episodes}: {what}. "
        f"Its {field} {rate:g} is too large for these examples; try a smaller one (e.g. {rate / 10:g})",
        field=field,
    )


def _heldout_accuracy(forward: EpisodeForward, train: Examples, heldout: Examples) -> float | None:
    if len(heldout) == 0:
        return None
    with torch.no_grad():
        fear = forward(train.features, train.labels, heldout.features)
    return float(((fear >= 0.5) == (heldout.labels == 1)).float().mean())
