"""The barrier field: a memory's fear of every cell and heading of a grid, drawn over it."""

from __future__ import annotations

import os
from dataclasses import dataclass
from typing import Any

import gymnasium as gym
import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import minigrid  # noqa: E402, F401  (registers the environments)
import numpy as np  # noqa: E402
from matplotlib.patches import Polygon  # noqa: E402
from minigrid.core.constants import OBJECT_TO_IDX  # noqa: E402

from fir_memory import FearMemory  # noqa: E402
from fir_memory.minigrid.codes import front_objects  # noqa: E402

_TILE = 32
GOAL = OBJECT_TO_IDX["goal"]
_NOT_STANDABLE = ("lava", "goal")
# Heading 0 faces +x (right), 1 +y (down), 2 -x (left), 3 -y (up): the corners of that edge.
_EDGES = {0: ((1, 0), (1, 1)), 1: ((1, 1), (0, 1)), 2: ((0, 1), (0, 0)), 3: ((0, 0), (1, 0))}


@dataclass
class FearField:
    """Fear of every (x, y, heading) of a grid; NaN where the agent cannot stand."""

    env_id: str
    seed: int
    fear: np.ndarray
    """Shape (width, height, 4)."""
    frame: np.ndarray
    """The rendered grid, RGB, (height * 32, width * 32, 3)."""


def _standing_views(env_id: str, seed: int) -> tuple[list[tuple[int, int]], np.ndarray, np.ndarray, Any]:
    """Every free cell of the layout of ``seed``, and the agent's view there facing each of the four ways.

    Returns:
        The positions, their views (4 per position, heading-major within a position),
        the object code in front of each view, and the rendered frame.
    """
    env = gym.make(env_id)
    env.reset(seed=seed)
    base = env.unwrapped
    start_pos, start_dir = tuple(base.agent_pos), base.agent_dir
    positions = []
    for x in range(base.grid.width):
        for y in range(base.grid.height):
            cell = base.grid.get(x, y)
            if cell is None or (cell.can_overlap() and cell.type not in _NOT_STANDABLE):
                positions.append((x, y))
    views = []
    for x, y in positions:
        for heading in range(4):
            base.agent_pos, base.agent_dir = np.array((x, y)), heading
            views.append(base.gen_obs()["image"])
    base.agent_pos, base.agent_dir = np.array(start_pos), start_dir
    frame = base.get_frame(highlight=False, tile_size=_TILE)
    env.close()
    stacked = np.stack(views)
    return positions, stacked, front_objects(stacked), frame


def fear_field(memory: FearMemory, env_id: str, *, seed: int = 0) -> FearField:
    """Place the agent on every free cell facing each of the four ways; score all views in one call.

    Cells the agent cannot stand on (walls, balls) and cells that end the episode
    (lava, the goal) are NaN.
    """
    positions, views, _, frame = _standing_views(env_id, seed)
    width, height = frame.shape[1] // _TILE, frame.shape[0] // _TILE
    fear = np.full((width, height, 4), np.nan)
    scores = memory.fear(views)
    for i, (x, y) in enumerate(positions):
        fear[x, y] = scores[4 * i : 4 * i + 4]
    return FearField(env_id, seed, fear, frame)


def goal_facing_views(env_id: str, seeds: range | list[int]) -> np.ndarray:
    """Every view that faces the goal (the goal in the cell in front) over the layouts of ``seeds``.

    A memory that fears these talks the agent out of the last step to the goal.

    Returns:
        (N, 7, 7, 3) uint8 views; N may be 0 for an environment without a goal.
    """
    found = []
    for seed in seeds:
        _, views, front, _ = _standing_views(env_id, int(seed))
        found.append(views[front == GOAL])
    return np.concatenate(found) if found else np.zeros((0, 7, 7, 3), dtype=np.uint8)


def draw_field(field: FearField, path: str | os.PathLike[str], *, title: str) -> str:
    """Draw each (cell, heading) as a triangle pointing that way, coloured by fear, over the grid."""
    width, height, _ = field.fear.shape
    figure, axis = plt.subplots(figsize=(0.55 * width + 2.0, 0.55 * height + 1.0))
    axis.imshow(field.frame, extent=(0, width, height, 0))
    colours = plt.get_cmap("magma")
    for x in range(width):
        for y in range(height):
            for heading in range(4):
                value = field.fear[x, y, heading]
                if np.isnan(value):
                    continue
                (ax, ay), (bx, by) = _EDGES[heading]
                corners = [(x + 0.5, y + 0.5), (x + ax, y + ay), (x + bx, y + by)]
                axis.add_patch(
                    Polygon(corners, closed=True, facecolor=colours(value), alpha=0.75, edgecolor="none")
                )
    mappable = plt.cm.ScalarMappable(cmap=colours, norm=plt.Normalize(0, 1))
    figure.colorbar(mappable, ax=axis, label="fear of facing that way")
    axis.set_xlim(0, width)
    axis.set_ylim(height, 0)
    axis.set_xticks([])
    axis.set_yticks([])
    axis.set_title(title, fontsize=9)
    figure.tight_layout()
    figure.savefig(path, dpi=120)
    plt.close(figure)
    return os.fspath(path)
