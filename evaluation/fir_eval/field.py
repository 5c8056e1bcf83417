"""The barrier field: a memory's fear of every cell and heading of a grid, drawn over it."""

from __future__ import annotations

import os
from dataclasses import dataclass

import gymnasium as gym
import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import minigrid  # noqa: E402, F401  (registers the environments)
import numpy as np  # noqa: E402
from matplotlib.patches import Polygon  # noqa: E402

from fir_memory import FearMemory  # noqa: E402

_TILE = 32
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


def fear_field(memory: FearMemory, env_id: str, *, seed: int = 0) -> FearField:
    """Place the agent on every free cell facing each of the four ways; score all views in one call.

    Cells the agent cannot stand on (walls, balls) and cells that end the episode
    (lava, the goal) are NaN.
    """
    env = gym.make(env_id)
    env.reset(seed=seed)
    base = env.unwrapped
    start_pos, start_dir = tuple(base.agent_pos), base.agent_dir
    width, height = base.grid.width, base.grid.height
    positions = []
    for x in range(width):
        for y in range(height):
            cell = base.grid.get(x, y)
            if cell is None or (cell.can_overlap() and cell.type not in _NOT_STANDABLE):
                positions.append((x, y))
    views = []
    for x, y in positions:
        for heading in range(4):
            base.agent_pos, base.agent_dir = np.array((x, y)), heading
            views.append(base.gen_obs()["image"])
    fear = np.full((width, height, 4), np.nan)
    scores = memory.fear(np.stack(views))
    for i, (x, y) in enumerate(positions):
        fear[x, y] = scores[4 * i : 4 * i + 4]
    base.agent_pos, base.agent_dir = np.array(start_pos), start_dir
    frame = base.get_frame(highlight=False, tile_size=_TILE)
    env.close()
    return FearField(env_id, seed, fear, frame)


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
