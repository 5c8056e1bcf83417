"""The barrier field: every free cell and heading, one memory call, drawn to a PNG."""

import matplotlib.pyplot as plt
import numpy as np

import fir_memory
from fir_eval.field import draw_field, fear_field


def test_the_oracle_field_marks_exactly_the_headings_that_face_lava(tmp_path):
    oracle = fir_memory.create("oracle")
    calls = []
    original = oracle.fear
    oracle.fear = lambda obs: calls.append(len(obs)) or original(obs)
    field = fear_field(oracle, "MiniGrid-DistShift1-v0", seed=0)
    assert len(calls) == 1
    import gymnasium as gym

    env = gym.make("MiniGrid-DistShift1-v0")
    env.reset(seed=0)
    grid = env.unwrapped.grid
    steps = {0: (1, 0), 1: (0, 1), 2: (-1, 0), 3: (0, -1)}
    checked = 0
    for x in range(grid.width):
        for y in range(grid.height):
            cell = grid.get(x, y)
            if cell is not None and (not cell.can_overlap() or cell.type in ("lava", "goal")):
                assert np.isnan(field.fear[x, y]).all()
                continue
            for heading, (dx, dy) in steps.items():
                ahead = grid.get(x + dx, y + dy)
                assert field.fear[x, y, heading] == float(ahead is not None and ahead.type == "lava")
                checked += 1
    assert checked > 50 and np.nansum(field.fear) > 0

    path = draw_field(field, tmp_path / "field.png", title="oracle on DistShift1")
    image = plt.imread(path)
    assert image.shape[0] > 200 and image[..., :3].std() > 0.05


def test_goal_facing_views_face_the_goal_on_every_layout():
    from fir_eval.field import GOAL, goal_facing_views
    from fir_memory.minigrid.codes import front_objects

    views = goal_facing_views("MiniGrid-DistShift1-v0", range(3))
    assert len(views) >= 3 and (front_objects(views) == GOAL).all()
    oracle = fir_memory.create("oracle")
    assert (oracle.fear(views) == 0).all()
