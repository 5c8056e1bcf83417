import numpy as np
import pytest

import fir_memory
from fir_memory import ConfigError
from fir_memory.minigrid import codes
from fir_memory.minigrid.collection import labelled


def view_with_front(obj: int) -> np.ndarray:
    view = np.ones((7, 7, 3), dtype=np.uint8)
    view[..., 1:] = 0
    view[3, 5, 0] = obj
    return view


@pytest.mark.parametrize(
    ("obj", "expected"),
    [(codes.LAVA, 1.0), (codes.BALL, 1.0), (codes.WALL, 0.0), (8, 0.0), (1, 0.0), (codes.UNSEEN, 0.0)],
)
def test_oracle_fears_exactly_lava_and_balls_in_front(obj, expected):
    assert fir_memory.create("oracle").fear(view_with_front(obj)) == expected


def test_oracle_ignores_hazards_anywhere_but_in_front():
    view = view_with_front(1)
    view[3, 4, 0] = codes.LAVA
    view[2, 5, 0] = codes.BALL
    assert fir_memory.create("oracle", focus_sigma=1.0).fear(view) == 0.0


def test_oracle_needs_no_fit_and_is_perfect_on_transfer_environments():
    oracle = fir_memory.create("oracle", channels="all")
    data = labelled("MiniGrid-Dynamic-Obstacles-6x6-v0", 60, seed=4)
    assert oracle.accuracy(data) == 1.0


def test_oracle_refuses_the_vector_encoder():
    with pytest.raises(ConfigError, match="encoder"):
        fir_memory.create("oracle", encoder="vector")
