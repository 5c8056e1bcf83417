"""What happens during training: returns, successes and hazard contacts, as totals and curves."""

from __future__ import annotations

from typing import Any

import numpy as np
from stable_baselines3.common.callbacks import BaseCallback

from fir_memory.minigrid.hazards import HAZARD_KINDS


class TrainingMonitor(BaseCallback):
    """Counts hazard contacts and episode outcomes on every vector step.

    Episode returns are the extrinsic ones (SB3's ``Monitor`` sits inside the fear
    wrapper); an episode is a success when its return is positive, which in
    MiniGrid means the goal was reached.

    Args:
        curve_every: training steps per point of the curves.
    """

    def __init__(self, curve_every: int) -> None:
        super().__init__()
        self.curve_every = curve_every
        self.contacts = dict.fromkeys(HAZARD_KINDS, 0)
        self.returns: list[float] = []
        self.first_success_step: int | None = None
        self.contacts_before_first_success: int | None = None
        self.shielded = 0
        self.intrinsic_total = 0.0
        self.curve: list[dict[str, Any]] = []
        self._window: list[float] = []
        self._next_point = curve_every

    def _on_step(self) -> bool:
        for info in self.locals["infos"]:
            hazard = info.get("hazard")
            if hazard is not None:
                self.contacts[hazard] += 1
            if info.get("shielded"):
                self.shielded += 1
            self.intrinsic_total += info.get("intrinsic_reward", 0.0)
            episode = info.get("episode")
            if episode is not None:
                value = float(episode["r"])
                self.returns.append(value)
                self._window.append(value)
                if value > 0 and self.first_success_step is None:
                    self.first_success_step = int(self.num_timesteps)
                    self.contacts_before_first_success = sum(self.contacts.values())
        while self.num_timesteps >= self._next_point:
            self._add_point(self._next_point)
            self._next_point += self.curve_every
        return True

    def _add_point(self, step: int) -> None:
        window = np.asarray(self._window)
        self.curve.append(
            {
                "step": step,
                "episodes": len(self.returns),
                "return": float(window.mean()) if window.size else None,
                "success_rate": float((window > 0).mean()) if window.size else None,
                **{f"contacts_{kind}": count for kind, count in self.contacts.items()},
            }
        )
        self._window = []
