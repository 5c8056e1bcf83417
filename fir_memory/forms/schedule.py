"""Schedules: a multiplier in [0, 1] on a fear term, as a function of the training step.

Fear that phases in guards exploration only once the agent has had a chance to
find the goal; fear that anneals out lets the final policy be optimised on the
task's own reward. A :class:`FearSchedule` does either or both::

    FearSchedule(phase_in=(0, 20_000))               # 0 at step 0, 1 from step 20,000 on
    FearSchedule(anneal_out=(40_000, 70_000))        # 1 until 40,000, 0 from 70,000 on
    FearSchedule((0, 20_000), (60_000, 100_000), shape="cosine")

The weight depends on the step alone, so a wrapper that keeps its step count
(part of its state) is deterministic and resumable.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

from fir_memory.settings import Settings, require


def _ramp(step: float, start: int, end: int, shape: str) -> float:
    """0 before ``start``, 1 from ``end`` on, linear or cosine in between."""
    if step <= start:
        return 0.0
    if step >= end:
        return 1.0
    progress = (step - start) / (end - start)
    return progress if shape == "linear" else 0.5 - 0.5 * math.cos(math.pi * progress)


@dataclass(frozen=True)
class FearSchedule(Settings):
    """A multiplier on a fear term: phases in from ``phase_in[0]`` to ``phase_in[1]``, anneals out after.

    Args:
        phase_in: (start, end) environment steps over which the weight rises from 0 to 1;
            None: 1 from the start.
        anneal_out: (start, end) over which it falls from 1 to 0; None: never.
        shape: "linear" or "cosine" ramps.
    """

    phase_in: tuple[int, int] | None = None
    anneal_out: tuple[int, int] | None = None
    shape: Literal["linear", "cosine"] = "linear"

    def validate(self) -> None:
        for name in ("phase_in", "anneal_out"):
            window = getattr(self, name)
            if window is not None:
                ok = 0 <= window[0] <= window[1]
                require(self, name, ok, "(start, end) steps with 0 <= start <= end")
        if self.phase_in and self.anneal_out:
            ok = self.anneal_out[0] >= self.phase_in[1]
            require(self, "anneal_out", ok, f"a window that starts after phase_in {self.phase_in} ends")

    def weight(self, step: int) -> float:
        """The multiplier at environment step ``step``.

        A window whose start equals its end is a step: 0 before it, 1 (phase-in) or
        0 (anneal-out) from it on.
        """
        value = 1.0
        if self.phase_in is not None:
            start, end = self.phase_in
            value = 1.0 if step >= end else _ramp(step, start, end, self.shape)
        if self.anneal_out is not None:
            start, end = self.anneal_out
            value *= 0.0 if step >= end else 1.0 - _ramp(step, start, end, self.shape)
        return value


CONSTANT = FearSchedule()
"""Weight 1 at every step."""
