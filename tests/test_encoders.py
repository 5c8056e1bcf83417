import math

import numpy as np
import pytest
import torch

from fir_memory import ObservationError
from fir_memory.encoders import VectorEncoder
from fir_memory.minigrid import codes
from fir_memory.minigrid.encoder import MiniGridEncoder


def empty_view() -> np.ndarray:
    view = np.zeros((7, 7, 3), dtype=np.uint8)
    view[..., 0] = 1  # empty floor everywhere
    return view


def test_one_hot_marks_each_cell_object():
    view = empty_view()
    view[3, 5, 0] = codes.LAVA
    view[0, 0, 0] = codes.WALL
    encoder = MiniGridEncoder()
    features = encoder.encode(encoder.batch(view)[0])
    assert features.shape == (1, 539)
    cells = encoder.cell_view(features)[0]
    assert cells[3, 5, codes.LAVA] == 1 and cells[3, 5].sum() == 1
    assert cells[0, 0, codes.WALL] == 1
    assert cells[1, 1, 1] == 1
    assert features.sum() == 49
    assert encoder.binary


@pytest.mark.parametrize("channels", ["object", "all"])
def test_ones_per_view_is_what_every_encoded_view_holds(channels):
    # Random codes, the unseen code 0 included: each cell's block is a one-hot whatever its code.
    views = np.random.default_rng(0).integers(0, 3, size=(64, 7, 7, 3)).astype(np.uint8)
    encoder = MiniGridEncoder(channels=channels)
    for batch in (views[:8], views):  # numpy and torch encodings
        sums = encoder.encode(encoder.batch(batch)[0]).sum(dim=1)
        assert encoder.ones_per_view == (49 if channels == "object" else 147)
        assert (sums == encoder.ones_per_view).all()
    assert MiniGridEncoder(focus_sigma=1.0).ones_per_view is None  # weighted: not 0/1
    assert VectorEncoder().ones_per_view is None


def test_all_channels_add_colour_and_state_blocks():
    view = empty_view()
    view[2, 4] = (codes.BALL, 2, 0)
    encoder = MiniGridEncoder(channels="all")
    cells = encoder.cell_view(encoder.encode(encoder.batch(view)[0]))[0]
    assert encoder.feature_dim == 49 * 20
    assert cells[2, 4, codes.BALL] == 1
    assert cells[2, 4, codes.NUM_OBJECTS + 2] == 1
    assert cells[2, 4, codes.NUM_OBJECTS + codes.NUM_COLORS + 0] == 1
    assert cells[2, 4].sum() == 3


def test_focus_weights_cells_by_distance_to_the_front_cell():
    encoder = MiniGridEncoder(focus_sigma=2.0)
    cells = encoder.cell_view(encoder.encode(encoder.batch(empty_view())[0]))[0]
    assert cells[3, 5, 1] == pytest.approx(1.0)
    assert cells[3, 6, 1] == pytest.approx(math.exp(-1 / 2))
    assert cells[0, 0, 1] == pytest.approx(math.exp(-math.hypot(3, 5) / 2))
    assert not encoder.binary


def test_a_batch_encodes_each_row_like_a_single_view():
    rng = np.random.default_rng(0)
    batch = rng.integers(0, 11, size=(5, 7, 7, 3)).astype(np.uint8)
    batch[..., 1] %= 6
    batch[..., 2] %= 3
    encoder = MiniGridEncoder(channels="all")
    together = encoder.encode(encoder.batch(batch)[0])
    apart = torch.cat([encoder.encode(encoder.batch(view)[0]) for view in batch])
    assert torch.equal(together, apart)


def test_single_observation_is_flagged():
    encoder = MiniGridEncoder()
    assert encoder.batch(empty_view())[1] is True
    assert encoder.batch(empty_view()[None])[1] is False


@pytest.mark.parametrize(
    ("obs", "phrase"),
    [
        (np.zeros((7, 7), dtype=np.uint8), r"shape \(7, 7, 3\) or \(B, 7, 7, 3\), got shape \(7, 7\)"),
        (np.zeros((2, 3, 7, 7), dtype=np.uint8), "channel-first"),
        (np.zeros((56, 56, 3), dtype=np.uint8), "RGB pixels"),
        (np.zeros((7, 7, 3), dtype=np.float32), "integer object/colour/state codes.*float32"),
        (np.zeros((7, 7, 3), dtype=bool), "integer"),
        (np.full((7, 7, 3), 11, dtype=np.uint8), r"object codes must lie in \[0, 10\]"),
        ({"image": np.zeros((7, 7, 3), dtype=np.uint8)}, "pass its 'image' entry"),
        ("lava", "numpy array or torch tensor"),
    ],
)
def test_bad_minigrid_observations_are_refused(obs, phrase):
    with pytest.raises(ObservationError, match=phrase):
        MiniGridEncoder().batch(obs)


def test_colour_codes_are_checked_when_they_are_encoded():
    view = empty_view()
    view[0, 0, 1] = 9
    MiniGridEncoder().batch(view)  # object-only encoding ignores colour
    with pytest.raises(ObservationError, match="colour codes"):
        MiniGridEncoder(channels="all").batch(view)


def test_vector_encoder_learns_its_width_and_refuses_others():
    encoder = VectorEncoder()
    encoder.fit(np.zeros((4, 3)))
    assert encoder.feature_dim == 3
    tensor, single = encoder.batch(np.ones(3, dtype=np.float64))
    assert single and tensor.dtype == torch.float32
    with pytest.raises(ObservationError, match="width 3"):
        encoder.batch(np.zeros((2, 4)))
    with pytest.raises(ObservationError, match=r"\(D,\) or \(B, D\)"):
        encoder.batch(np.zeros((2, 3, 1)))


def test_vector_encoder_refuses_nan_and_names_the_row():
    batch = np.zeros((3, 2))
    batch[2, 1] = np.nan
    with pytest.raises(ObservationError, match="observation 2 of the batch contains NaN"):
        VectorEncoder().batch(batch)
    batch[2, 1] = np.inf
    with pytest.raises(ObservationError, match="NaN or infinite"):
        VectorEncoder().batch(batch)


@pytest.mark.parametrize("channels", ["object", "all"])
@pytest.mark.parametrize("focus", [None, 1.5])
def test_small_and_large_batches_encode_alike(channels, focus):
    rng = np.random.default_rng(3)
    views = rng.integers(0, 3, size=(1500, 7, 7, 3)).astype(np.uint8)
    views[..., 0] = rng.integers(0, 11, size=(1500, 7, 7))
    encoder = MiniGridEncoder(focus_sigma=focus, channels=channels)
    large = encoder.encode(encoder.batch(views)[0])  # above the numpy threshold: torch
    small = torch.cat([encoder.encode(encoder.batch(views[i : i + 500])[0]) for i in range(0, 1500, 500)])
    assert torch.equal(large, small)
    assert large.dtype == small.dtype == torch.float32
