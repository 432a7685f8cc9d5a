"""The replay's uint8 storage of the pixel columns of flat observations (``pixel_slice``)."""

import numpy as np
import pytest
import torch

from rrlfd.errors import DataError
from rrlfd.rl.replay import MixedReplay, ReplayBuffer, replay_nbytes

OBS_DIM, ACTION_DIM = 17, 2
PIXELS = (3, 15)  # 12 pixel columns in the middle: 3 float columns before, 2 after


def observation(i: int) -> np.ndarray:
    """[F] observation number ``i``: fractional floats outside the pixel columns, integers 0..255 inside."""
    obs = np.linspace(-1.0, 1.0, OBS_DIM, dtype=np.float32) * (i + 0.25)
    obs[PIXELS[0] : PIXELS[1]] = (np.arange(12) * 37 + i * 11) % 256
    return obs


def transition(i: int) -> tuple[np.ndarray, np.ndarray, float, float, np.ndarray]:
    """Transition ``i``, recognisable by ``r_t == i``."""
    return observation(i), np.full(ACTION_DIM, -i, np.float32), float(i), 0.9, observation(i + 1000)


def batch_of(indices: range) -> dict[str, np.ndarray]:
    """``TransitionBuffer.drain``'s arrays for the transitions ``indices``."""
    rows = [transition(i) for i in indices]
    keys = ("o_tm1", "a_tm1", "r_t", "discount_t", "o_t")
    return {
        k: np.asarray(np.stack(c), np.float32) for k, c in zip(keys, zip(*rows, strict=True), strict=True)
    }


def assert_batch_exact(batch, numbers: set[int] | None = None) -> None:
    """Every sampled row equals the transition its ``r_t`` names, bit for bit (and is one of ``numbers``)."""
    for row in range(len(batch.r_t)):
        i = int(batch.r_t[row])
        assert numbers is None or i in numbers
        o_tm1, a_tm1, _, _, o_t = transition(i)
        np.testing.assert_array_equal(batch.o_tm1[row].numpy(), o_tm1)
        np.testing.assert_array_equal(batch.o_t[row].numpy(), o_t)
        np.testing.assert_array_equal(batch.a_tm1[row].numpy(), a_tm1)


def stored_copy(replay: ReplayBuffer) -> dict[str, np.ndarray]:
    keys = ("o_tm1", "a_tm1", "r_t", "discount_t", "o_t", "o_tm1_pixels", "o_t_pixels")
    return {k: getattr(replay, k).copy() for k in keys if getattr(replay, k) is not None}


def test_round_trip_of_add_add_batch_and_sample_is_exact():
    replay = ReplayBuffer(OBS_DIM, ACTION_DIM, capacity=16, seed=1, pixel_slice=PIXELS)
    assert replay.pixel_slice == PIXELS
    assert replay.o_tm1.shape == replay.o_t.shape == (16, OBS_DIM - 12) and replay.o_tm1.dtype == np.float32
    assert replay.o_tm1_pixels.shape == replay.o_t_pixels.shape == (16, 12)
    assert replay.o_tm1_pixels.dtype == np.uint8
    for i in range(4):
        replay.add(*transition(i))
    replay.add_batch(batch_of(range(4, 10)))
    np.testing.assert_array_equal(replay.o_tm1_pixels[7], observation(7)[3:15])
    np.testing.assert_array_equal(replay.o_tm1[7], np.concatenate([observation(7)[:3], observation(7)[15:]]))
    batch = replay.sample(64)
    assert batch.o_tm1.shape == batch.o_t.shape == (64, OBS_DIM) and batch.o_tm1.dtype == torch.float32
    assert_batch_exact(batch, set(range(10)))


def test_fifo_overwrites_the_oldest_with_pixels():
    replay = ReplayBuffer(OBS_DIM, ACTION_DIM, capacity=3, pixel_slice=PIXELS)
    for i in range(5):
        replay.add(*transition(i))
    assert len(replay) == 3 and replay.num_added == 5
    assert replay.r_t.tolist() == [3, 4, 2]
    np.testing.assert_array_equal(replay.o_t_pixels[0], observation(1003)[3:15])
    replay.add_batch(batch_of(range(5, 12)))  # longer than the buffer: only its last 3 rows stay
    assert replay.r_t.tolist() == [9, 10, 11] and replay.num_added == 12  # it began at slot 2
    np.testing.assert_array_equal(replay.o_tm1_pixels[0], observation(9)[3:15])
    assert_batch_exact(replay.sample(32), {9, 10, 11})


@pytest.mark.parametrize(
    "bad", [0.5, 256.0, -1.0, float("nan"), float("inf")], ids=["fraction", "256", "negative", "nan", "inf"]
)
def test_bad_pixels_are_refused_and_nothing_changes(bad):
    replay = ReplayBuffer(OBS_DIM, ACTION_DIM, capacity=4, pixel_slice=PIXELS)
    for i in range(6):
        replay.add(*transition(i))
    before = stored_copy(replay)
    o_tm1, a_tm1, r_t, discount_t, o_t = transition(50)
    o_t[PIXELS[1] - 1] = bad  # o_tm1 is valid: the refusal must come before o_tm1 is written
    with pytest.raises(
        DataError, match=r"o_t columns \[3, 15\] \(pixel_slice\) must hold integers in 0..255"
    ):
        replay.add(o_tm1, a_tm1, r_t, discount_t, o_t)
    batch = batch_of(range(50, 53))
    batch["o_t"][2, PIXELS[0]] = bad
    with pytest.raises(DataError, match="pass raw pixel values"):
        replay.add_batch(batch)
    assert len(replay) == 4 and replay.num_added == 6
    for key, array in before.items():
        np.testing.assert_array_equal(getattr(replay, key), array)
    normalised = batch_of(range(50, 52))
    normalised["o_tm1"][:, 3:15] /= 255.0
    with pytest.raises(DataError, match="o_tm1 columns"):
        replay.add_batch(normalised)
    outside = batch_of(range(60, 61))
    outside["o_tm1"][0, 0] = 1000.5  # a float column: anything goes there
    replay.add_batch(outside)
    assert replay.o_tm1[2, 0] == np.float32(1000.5)


def test_nbytes_is_the_arrays_sum_and_pixels_take_4x_less():
    for pixel_slice in (None, PIXELS):
        replay = ReplayBuffer(OBS_DIM, ACTION_DIM, capacity=7, pixel_slice=pixel_slice)
        arrays = [replay.o_tm1, replay.a_tm1, replay.r_t, replay.discount_t, replay.o_t]
        arrays += [x for x in (replay.o_tm1_pixels, replay.o_t_pixels) if x is not None]
        assert replay.nbytes == sum(x.nbytes for x in arrays)
        assert replay.nbytes == replay_nbytes(OBS_DIM, ACTION_DIM, 7, pixel_slice)
    assert replay_nbytes(OBS_DIM, ACTION_DIM, 7) == 7 * (2 * OBS_DIM + ACTION_DIM + 2) * 4
    image_dim = 64 * 64 * 3
    with_pixels = ReplayBuffer(image_dim + 10, 4, capacity=10, pixel_slice=(0, image_dim))
    assert with_pixels.nbytes == replay_nbytes(image_dim + 10, 4, 10, (0, image_dim))
    ratio = replay_nbytes(image_dim + 10, 4, 10) / with_pixels.nbytes
    assert 3.9 < ratio <= 4.0
    frame = np.arange(image_dim + 10, dtype=np.float32) % 256
    frame[image_dim:] = -0.125  # the slice starts at column 0: the floats are all after it
    next_frame = frame.copy()
    next_frame[:image_dim] = 255 - frame[:image_dim]
    with_pixels.add(frame, np.zeros(4, np.float32), 1.0, 1.0, next_frame)
    batch = with_pixels.sample(256)  # B = 256 rows of F = 12298, the size the sampler is built for
    np.testing.assert_array_equal(batch.o_tm1[255].numpy(), frame)
    np.testing.assert_array_equal(batch.o_t[0].numpy(), next_frame)


def test_save_load_round_trip_with_pixels(tmp_path):
    replay = ReplayBuffer(OBS_DIM, ACTION_DIM, capacity=8, seed=3, pixel_slice=PIXELS)
    replay.add_batch(batch_of(range(11)))
    replay.sample(4)  # advance the generator
    replay.save(tmp_path / "replay.npz")
    restored = ReplayBuffer(OBS_DIM, ACTION_DIM, capacity=8, seed=99, pixel_slice=PIXELS)
    restored.load(tmp_path / "replay.npz")
    assert len(restored) == 8 and restored.num_added == 11
    for x, y in zip(replay.sample(16), restored.sample(16), strict=True):
        torch.testing.assert_close(x, y, rtol=0, atol=0)
    for key, array in stored_copy(replay).items():
        np.testing.assert_array_equal(getattr(restored, key), array)
    with np.load(tmp_path / "replay.npz") as data:
        assert data["o_tm1_pixels"].dtype == np.uint8 and data["pixel_slice"].tolist() == list(PIXELS)
    for other in (None, (3, 14)):
        fresh = ReplayBuffer(OBS_DIM, ACTION_DIM, capacity=8, pixel_slice=other)
        with pytest.raises(DataError, match=r"saved with pixel_slice \(3, 15\)"):
            fresh.load(tmp_path / "replay.npz")
        assert len(fresh) == 0


def test_an_old_format_state_without_pixels_still_loads(tmp_path):
    plain = ReplayBuffer(2, 3, capacity=4, seed=5)
    for i in range(3):
        plain.add(
            np.full(2, i + 0.5, np.float32), np.zeros(3, np.float32), float(i), 1.0, np.ones(2, np.float32)
        )
    state = plain.state_dict()
    assert int(state["version"]) == 1
    old_keys = {"o_tm1", "a_tm1", "r_t", "discount_t", "o_t", "version", "capacity", "next", "size"}
    assert set(state) == old_keys | {"num_added", "rng_state"}  # the format of before pixels, unchanged
    with (tmp_path / "old.npz").open("wb") as f:
        np.savez(f, **state)  # as the code before pixels wrote it
    restored = ReplayBuffer(2, 3, capacity=4)
    restored.load(tmp_path / "old.npz")
    assert len(restored) == 3 and restored.pixel_slice is None
    np.testing.assert_array_equal(restored.o_tm1[:3, 0], [0.5, 1.5, 2.5])
    with pytest.raises(DataError, match=r"saved with pixel_slice None, but this buffer has \(0, 1\)"):
        ReplayBuffer(2, 3, capacity=4, pixel_slice=(0, 1)).load(tmp_path / "old.npz")


def test_mixed_replay_with_pixels_concatenates_exact_rows(tmp_path):
    online = ReplayBuffer(OBS_DIM, ACTION_DIM, capacity=8, seed=0, pixel_slice=PIXELS)
    demos = ReplayBuffer(OBS_DIM, ACTION_DIM, capacity=8, seed=1, pixel_slice=PIXELS)
    demos.add_batch(batch_of(range(100, 105)))
    mixed = MixedReplay(online, demos, demo_fraction=0.25)
    assert mixed.pixel_slice == PIXELS and mixed.nbytes == online.nbytes + demos.nbytes
    for i in range(6):
        mixed.add(*transition(i))
    batch = mixed.sample(16)
    assert batch.o_tm1.shape == (16, OBS_DIM)
    assert set(batch.r_t[:12].int().tolist()) <= set(range(6))
    assert set(batch.r_t[12:].int().tolist()) <= set(range(100, 105))
    assert_batch_exact(batch)
    mixed.save(tmp_path / "mixed.npz")
    again = MixedReplay(
        ReplayBuffer(OBS_DIM, ACTION_DIM, capacity=8, pixel_slice=PIXELS), demos, demo_fraction=0.25
    )
    again.load(tmp_path / "mixed.npz")
    np.testing.assert_array_equal(again.online.o_t_pixels, online.o_t_pixels)


def test_mismatched_pixel_slices_are_refused():
    online = ReplayBuffer(OBS_DIM, ACTION_DIM, capacity=4, pixel_slice=PIXELS)
    for demo_slice in (None, (3, 14)):
        demos = ReplayBuffer(OBS_DIM, ACTION_DIM, capacity=4, pixel_slice=demo_slice)
        demos.add(*transition(0))
        with pytest.raises(ValueError, match="build both buffers with the same `pixel_slice`"):
            MixedReplay(online, demos, demo_fraction=0.5)


@pytest.mark.parametrize(
    "pixel_slice", [(5, 5), (6, 5), (-1, 3), (0, OBS_DIM + 1), (0.0, 4), (1, 2, 3), (True, 4)]
)
def test_invalid_pixel_slices_are_refused(pixel_slice):
    with pytest.raises(ValueError, match=r"pixel_slice must be \(a, b\) with integers 0 <= a < b <= obs_dim"):
        ReplayBuffer(OBS_DIM, ACTION_DIM, capacity=4, pixel_slice=pixel_slice)
    with pytest.raises(ValueError, match="pixel_slice must be"):
        replay_nbytes(OBS_DIM, ACTION_DIM, 4, pixel_slice)
