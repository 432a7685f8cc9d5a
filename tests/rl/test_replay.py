"""N-step adder (termination vs truncation) and the FIFO replay buffer."""

import numpy as np
import pytest
import torch

from rrlfd.errors import DataError, MissingFileError
from rrlfd.rl.adders import NStepTransitionAdder
from rrlfd.rl.replay import ReplayBuffer

GAMMA = 0.5


def run_episode(adder: NStepTransitionAdder, rewards: list[float], terminated: bool) -> None:
    """Observation at step t is [t]; action is [10 + t]; the episode ends after len(rewards) steps."""
    adder.add_first(np.array([0.0]))
    for t, reward in enumerate(rewards):
        last = t == len(rewards) - 1
        adder.add(
            np.array([10.0 + t]), reward, np.array([t + 1.0]), last and terminated, last and not terminated
        )


def assert_stored(replay: ReplayBuffer, expected: list[tuple[float, ...]]) -> None:
    """Compare the rows (o_tm1, a_tm1, r_t, discount_t, o_t) in insertion order."""
    n = len(replay)
    rows = np.stack(
        [replay.o_tm1[:n, 0], replay.a_tm1[:n, 0], replay.r_t[:n], replay.discount_t[:n], replay.o_t[:n, 0]]
    )
    np.testing.assert_allclose(rows.T, np.array(expected, np.float64), rtol=0, atol=1e-6)


def test_n_step_returns_and_discounts_with_a_termination():
    replay = ReplayBuffer(1, 1, capacity=10)
    run_episode(NStepTransitionAdder(replay, n_step=3, discount=GAMMA), [1.0, 2.0, 3.0, 4.0], terminated=True)
    assert_stored(
        replay,
        [
            (0, 10, 1 + 0.5 * 2 + 0.25 * 3, 0.125, 3),  # full window: bootstrap gamma^3 from s_3
            (1, 11, 2 + 0.5 * 3 + 0.25 * 4, 0.0, 4),  # window ends at the terminal step: no bootstrap
            (2, 12, 3 + 0.5 * 4, 0.0, 4),  # shorter transitions at the episode end
            (3, 13, 4, 0.0, 4),
        ],
    )


def test_n_step_returns_and_discounts_with_a_truncation_bootstrap():
    replay = ReplayBuffer(1, 1, capacity=10)
    run_episode(
        NStepTransitionAdder(replay, n_step=3, discount=GAMMA), [1.0, 2.0, 3.0, 4.0], terminated=False
    )
    assert_stored(
        replay,
        [
            (0, 10, 2.75, 0.125, 3),
            (1, 11, 4.5, 0.125, 4),
            (2, 12, 5.0, 0.25, 4),  # gamma^2: two steps summed, then bootstrap from the last observation
            (3, 13, 4.0, 0.5, 4),
        ],
    )


def test_episode_shorter_than_n_and_one_step_transitions():
    replay = ReplayBuffer(1, 1, capacity=10)
    adder = NStepTransitionAdder(replay, n_step=5, discount=GAMMA)
    run_episode(adder, [1.0, 1.0], terminated=True)
    run_episode(adder, [2.0], terminated=False)
    assert_stored(replay, [(0, 10, 1.5, 0, 2), (1, 11, 1, 0, 2), (0, 10, 2, 0.5, 1)])
    one_step = ReplayBuffer(1, 1, capacity=10)
    run_episode(NStepTransitionAdder(one_step, n_step=1, discount=GAMMA), [1.0, 2.0, 3.0], terminated=True)
    assert_stored(one_step, [(0, 10, 1, 0.5, 1), (1, 11, 2, 0.5, 2), (2, 12, 3, 0, 3)])


def test_adder_needs_add_first_and_a_new_episode_drops_unfinished_steps():
    replay = ReplayBuffer(1, 1, capacity=10)
    adder = NStepTransitionAdder(replay, n_step=3, discount=GAMMA)
    with pytest.raises(RuntimeError, match="before add_first"):
        adder.add(np.zeros(1), 0.0, np.zeros(1), False, False)
    adder.add_first(np.zeros(1))
    adder.add(np.zeros(1), 5.0, np.ones(1), False, False)  # abandoned: fewer than n steps, no episode end
    run_episode(adder, [1.0], terminated=True)
    assert_stored(replay, [(0, 10, 1, 0, 1)])
    with pytest.raises(RuntimeError, match="before add_first"):  # the episode has ended
        adder.add(np.zeros(1), 0.0, np.zeros(1), False, False)


def fill(replay: ReplayBuffer, count: int, start: int = 0) -> None:
    for i in range(start, start + count):
        replay.add(np.full(2, i, np.float32), np.full(3, -i, np.float32), float(i), 0.9, np.full(2, i + 1.0))


def test_fifo_overwrites_the_oldest():
    replay = ReplayBuffer(2, 3, capacity=3)
    fill(replay, 5)
    assert len(replay) == 3 and replay.num_added == 5
    assert sorted(replay.o_tm1[:, 0].tolist()) == [2, 3, 4]
    assert replay.r_t.tolist() == [3, 4, 2]  # slots 0 and 1 were overwritten by items 3 and 4


def test_sampling_is_uniform_reproducible_and_returns_tensors():
    a, b, c = (
        ReplayBuffer(2, 3, 100, seed=7),
        ReplayBuffer(2, 3, 100, seed=7),
        ReplayBuffer(2, 3, 100, seed=8),
    )
    for replay in (a, b, c):
        fill(replay, 50)
    batch_a, batch_b, batch_c = a.sample(32), b.sample(32), c.sample(32)
    for x, y in zip(batch_a, batch_b, strict=True):
        torch.testing.assert_close(x, y)
    assert not torch.equal(batch_a.r_t, batch_c.r_t)
    assert batch_a.o_tm1.shape == (32, 2) and batch_a.a_tm1.shape == (32, 3) and batch_a.r_t.shape == (32,)
    assert batch_a.o_tm1.dtype == torch.float32
    torch.testing.assert_close(batch_a.o_t[:, 0], batch_a.r_t + 1)  # rows stay together
    counts = np.bincount(a.sample(50_000).r_t.numpy().astype(int), minlength=50)
    assert counts.min() > 800 and counts.max() < 1200  # 1000 expected per item


def test_state_round_trip_through_npz(tmp_path):
    replay = ReplayBuffer(2, 3, capacity=8, seed=3)
    fill(replay, 11)
    replay.sample(4)  # advance the generator
    replay.save(tmp_path / "replay.npz")
    restored = ReplayBuffer(2, 3, capacity=8, seed=99)
    restored.load(tmp_path / "replay.npz")
    assert len(restored) == 8 and restored.num_added == 11
    for x, y in zip(replay.sample(16), restored.sample(16), strict=True):
        torch.testing.assert_close(x, y)
    fill(replay, 1, start=100)
    fill(restored, 1, start=100)
    np.testing.assert_array_equal(replay.o_tm1, restored.o_tm1)
    partial = ReplayBuffer(2, 3, capacity=8)
    fill(partial, 3)
    again = ReplayBuffer(2, 3, capacity=8)
    again.load_state_dict(partial.state_dict())
    assert len(again) == 3 and again.r_t[:3].tolist() == [0, 1, 2]


def test_replay_user_errors():
    replay = ReplayBuffer(2, 3, capacity=4)
    with pytest.raises(ValueError, match="empty replay buffer"):
        replay.sample(1)
    with pytest.raises(ValueError, match=r"replay o_tm1: expected shape \[2\], got \[3\]"):
        replay.add(np.zeros(3), np.zeros(3), 0.0, 1.0, np.zeros(2))
    with pytest.raises(DataError, match="capacity 4"):
        ReplayBuffer(2, 3, capacity=5).load_state_dict({**replay.state_dict(), "num_added": 9})  # wrapped
    with pytest.raises(DataError, match="array o_tm1 has shape"):
        ReplayBuffer(5, 3, capacity=4).load_state_dict(
            {**replay.state_dict(), "size": 0, "o_tm1": np.zeros((0, 2))}
        )
    with pytest.raises(MissingFileError, match="no replay state at"):
        replay.load(__import__("pathlib").Path("/nonexistent/replay.npz"))


def test_a_larger_buffer_takes_the_state_of_a_smaller_one_that_never_wrapped():
    small = ReplayBuffer(2, 1, capacity=4, seed=0)
    for i in range(3):
        small.add(np.full(2, i, np.float32), np.zeros(1, np.float32), float(i), 1.0, np.zeros(2, np.float32))
    large = ReplayBuffer(2, 1, capacity=8, seed=0)
    large.load_state_dict(small.state_dict())
    assert len(large) == 3
    large.add(np.full(2, 3, np.float32), np.zeros(1, np.float32), 3.0, 1.0, np.zeros(2, np.float32))
    np.testing.assert_array_equal(large.state_dict()["r_t"], [0.0, 1.0, 2.0, 3.0])
    for i in range(3, 5):  # the small buffer wraps: its oldest rows are gone, so it cannot grow
        small.add(np.zeros(2, np.float32), np.zeros(1, np.float32), float(i), 1.0, np.zeros(2, np.float32))
    with pytest.raises(DataError, match="capacity"):
        large.load_state_dict(small.state_dict())
