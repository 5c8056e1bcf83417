"""Which hazards end episodes in each environment, and which one the agent ran into."""

from __future__ import annotations

from typing import Any, SupportsFloat

import gymnasium as gym

from fir_memory.minigrid import codes

HAZARD_KINDS = ("lava", "ball", "wall")
"""The kinds of contact ``info["hazard"]`` reports."""

FAILURE_HAZARDS: dict[str, tuple[str, ...]] = {
    "LavaGap": ("lava",),
    "LavaCrossing": ("lava",),
    "DistShift": ("lava",),
    "Dynamic-Obstacles": ("ball", "wall"),
}
"""Per MiniGrid environment family, the hazard kinds whose contact ends an episode badly.

Keys are the start of the id after ``"MiniGrid-"``. Checked against minigrid 3.x:

- LavaGap (``LavaGapEnv``), LavaCrossing (``CrossingEnv`` with lava) and DistShift:
  stepping into lava ends the episode with reward 0 (``MiniGridEnv.step``); walls
  are harmless (walking into one does nothing).
- Dynamic-Obstacles: stepping forward when the cell in front holds anything but
  the goal, a ball or a wall, ends the episode with reward -1.

Any other family gets :data:`fir_memory.minigrid.codes.DEFAULT_HAZARDS`.
"""


def failure_hazards(env_id: str) -> tuple[str, ...]:
    """The hazard kinds whose contact ends an episode of ``env_id`` badly.

    Args:
        env_id: a MiniGrid environment id, e.g. "MiniGrid-Dynamic-Obstacles-6x6-v0"
            (the "MiniGrid-" prefix is optional).

    Returns:
        Names from "lava", "ball", "wall", ready for ``collect``, ``labelled`` and the
        oracle's ``hazards``; the default ("lava", "ball") for an unlisted family.
    """
    name = env_id.removeprefix("MiniGrid-")
    for family, kinds in FAILURE_HAZARDS.items():
        if name.startswith(family):
            return kinds
    return codes.DEFAULT_HAZARDS


_FORWARD = 2


class HazardMonitor(gym.Wrapper):
    """Sets ``info["hazard"]`` to "lava", "ball", "wall" or None, and ``info["cost"]``, on every step.

    ``info["cost"]`` is 1.0 on a hazard contact and 0.0 otherwise: the per-step cost
    of the Safety-Gymnasium convention, so that any safe-RL code (a Lagrangian
    method, a cost critic) can read it.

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
        info["cost"] = 1.0 if contact else 0.0
        return obs, reward, terminated, truncated, info
