"""Which hazard, if any, the agent ran into on each step."""

from __future__ import annotations

from typing import Any, SupportsFloat

import gymnasium as gym

HAZARD_KINDS = ("lava", "ball", "wall")
"""The kinds of contact ``info["hazard"]`` reports."""

_FORWARD = 2


class HazardMonitor(gym.Wrapper):
    """Sets ``info["hazard"]`` to "lava", "ball", "wall" or None on every step.

    A contact is a forward step into a cell holding that object which ends the
    episode: entering lava anywhere, and in Dynamic-Obstacles walking into a ball
    or a wall (both end the episode there with reward -1). Bumping into a wall
    where that is harmless is no contact. The object in front is read before the
    step, as Dynamic-Obstacles itself does before moving its balls.

    Args:
        env: a MiniGrid environment, possibly wrapped.
    """

    def step(self, action: Any) -> tuple[Any, SupportsFloat, bool, bool, dict[str, Any]]:
        base = self.env.unwrapped
        cell = base.grid.get(*base.front_pos)
        kind = cell.type if cell is not None else None
        obs, reward, terminated, truncated, info = self.env.step(action)
        contact = int(action) == _FORWARD and terminated and kind in HAZARD_KINDS
        info["hazard"] = kind if contact else None
        return obs, reward, terminated, truncated, info
