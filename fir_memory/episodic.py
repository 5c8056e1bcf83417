"""The base of learned backends: few-shot training over episodes, then a write of the examples.

Every learned backend fits the same way, so the sequence lives here once
(:meth:`EpisodicMemory.fit_features`):

1. train its parameters with :func:`~fir_memory.training.train_episodes`, each
   episode the backend's :meth:`~EpisodicMemory.episode` (skipped when nothing is
   trainable, e.g. a static Hopfield memory);
2. :meth:`~EpisodicMemory.after_training`, for a second phase (NAM calibrates
   its read-out scale there);
3. :meth:`~fir_memory.FearMemory.write_features` of all the training examples,
   under ``torch.no_grad()``;
4. the report's details: the loop's figures, then :meth:`~EpisodicMemory.report_details`.

Held-out examples only decide when training stops (``target_accuracy``). When
``fit`` was given none and a target is set, a stratified share
(:attr:`EpisodicMemory.validation_share`) of the training examples is kept out of
training to decide it, then written with the rest, and the report says so in
``details["validation"]``.

A backend that precomputes what ``score`` reads from its written contents calls
that step ``prepare_readout`` (the name the built-in backends share).
"""

from __future__ import annotations

from typing import Any, ClassVar

import torch
from torch import Tensor, nn

from fir_memory.config import ConfigT
from fir_memory.errors import NotSupportedError
from fir_memory.memory import Examples, FearMemory
from fir_memory.training import TrainingResult, train_episodes


class EpisodicMemory(FearMemory[ConfigT]):
    """A fear memory trained few-shot over support/query episodes (config: an ``EpisodicConfig``)."""

    validation_share: ClassVar[float] = 0.2
    """Share of each class of the training examples kept out of training to decide early stopping,
    when ``target_accuracy`` is set and fit was given no held-out set."""

    # -- what a learned backend fills in ---------------------------------------------------------

    def episode(self, support_x: Tensor, support_y: Tensor, query_x: Tensor) -> Tensor:
        """Write a support set into a fresh memory and give the fear of each query, differentiably.

        Args:
            support_x: (S, F) support features.
            support_y: (S,) their labels.
            query_x: (Q, F) query features.

        Returns:
            (Q,) fear in [0, 1].
        """
        raise NotSupportedError(f"{type(self).__name__} has no episode(): a learned backend fills it in")

    def trainable_parameters(self) -> list[nn.Parameter]:
        """What the episodes train: by default every parameter that requires a gradient."""
        return [p for p in self.parameters() if p.requires_grad]

    def after_training(self, train: Examples, validation: Examples) -> dict[str, Any]:
        """A phase after the episodes and before the write (nothing by default).

        Args:
            train: the examples the episodes trained on.
            validation: the held-out (or validation) examples, possibly empty.

        Returns:
            Figures for the fit report's details.
        """
        return {}

    def report_details(self, train: Examples, result: TrainingResult | None) -> dict[str, Any]:
        """Backend figures for the fit report, after the write (nothing by default).

        Args:
            train: every training example (all of them were written).
            result: what the episodes did; None when nothing was trainable.
        """
        return {}

    # -- the shared sequence ---------------------------------------------------------------------

    def fit_features(self, train: Examples, heldout: Examples) -> list[dict[str, float]] | None:
        training, validation, split = self._validation(train, heldout)
        parameters = self.trainable_parameters()
        result = None
        if parameters:
            result = train_episodes(
                self.episode, parameters, training, validation, self.config, name=self.name
            )
            self.fit_details.update(result.details())
            self.fit_details.update(self.after_training(training, validation))
        with torch.no_grad():
            self.write_features(train)
        if split:
            self.fit_details["validation"] = {
                "source": "training examples",
                "share": self.validation_share,
                "size": len(validation),
            }
        self.fit_details.update(self.report_details(train, result))
        return None if result is None else result.history

    def _validation(self, train: Examples, heldout: Examples) -> tuple[Examples, Examples, bool]:
        """(examples to train on, examples to stop on, whether the second were split from the first)."""
        if len(heldout) or getattr(self.config, "target_accuracy", None) is None:
            return train, heldout, False
        keep, held = [], []
        for cls in (0, 1):
            members = torch.nonzero(train.labels == cls).flatten()
            members = members[torch.randperm(len(members), device=members.device)]
            cut = min(max(1, round(self.validation_share * len(members))), max(len(members) - 1, 0))
            held.append(members[:cut])
            keep.append(members[cut:])
        kept, taken = torch.cat(keep).sort().values, torch.cat(held).sort().values
        return _subset(train, kept), _subset(train, taken), True


def _subset(examples: Examples, index: Tensor) -> Examples:
    return Examples(examples.features[index], examples.labels[index])
