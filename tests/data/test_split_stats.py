"""Train/validation splits, normalization statistics and the Normalizer module."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from rrlfd import keys as rk
from rrlfd.data import (
    ArrayStats,
    DataSplit,
    DemoArrays,
    Normalizer,
    NormStats,
    compute_bc_stats,
    compute_norm_stats,
    make_split,
)
from rrlfd.envs import get_task
from rrlfd.errors import ConfigError, DataError
from tests.data.synthetic import KEY_DIMS, make_episode

LENGTHS = (40, 60, 50, 50)  # N = 200


def test_default_split_is_the_tail_of_the_timesteps() -> None:
    split = make_split(LENGTHS)
    assert split.val_indices == tuple(range(190, 200))  # the last 5 % of the last demo, as the original
    np.testing.assert_array_equal(split.indices("train"), np.arange(190))
    assert split.val_mask.sum() == 10


def test_seeded_splits_are_reproducible_and_differ_between_seeds() -> None:
    first, again, other = (
        make_split(LENGTHS, seed=3),
        make_split(LENGTHS, seed=3),
        make_split(LENGTHS, seed=4),
    )
    assert first == again
    assert first.val_indices != other.val_indices
    assert len(first.val_indices) == len(other.val_indices) == 10
    assert first.val_indices != tuple(range(190, 200))


def test_split_by_episode_takes_whole_episodes() -> None:
    tail = make_split(LENGTHS, val_size=1, by="episode")
    assert tail.val_indices == tuple(range(150, 200))
    seeded = make_split(LENGTHS, val_size=0.5, by="episode", seed=0)
    val = np.asarray(seeded.val_indices)
    starts = np.cumsum((0, *LENGTHS))
    chosen = [e for e in range(4) if np.isin(np.arange(starts[e], starts[e + 1]), val).all()]
    assert len(chosen) == 2 and len(val) == sum(LENGTHS[e] for e in chosen)


def test_split_round_trips_through_json_and_checks_its_dataset() -> None:
    split = make_split(LENGTHS, seed=11)
    again = DataSplit.from_dict(json.loads(json.dumps(split.to_dict())))
    assert again == split
    split.check_matches(LENGTHS, "demos.h5")
    with pytest.raises(DataError, match=r"made for 4 episodes \(200 steps\), but demos\.h5 has 3"):
        split.check_matches(LENGTHS[:3], "demos.h5")


@pytest.mark.parametrize(
    ("val_size", "by", "match"),
    [
        (0.0, "timestep", "`val_size` must be positive"),
        (200, "timestep", "leaves no training timesteps out of 200"),
        (4, "episode", "leaves no training episodes out of 4"),
    ],
)
def test_split_that_leaves_no_training_data_is_refused(val_size: float, by: str, match: str) -> None:
    with pytest.raises(ConfigError, match=match):
        make_split(LENGTHS, val_size=val_size, by=by)  # type: ignore[arg-type]


def _pick_arrays() -> DemoArrays:
    episodes = [make_episode("pick", t, 8, seed=i) for i, t in enumerate(LENGTHS)]
    return DemoArrays.from_episodes(episodes, get_task("pick"))


def test_stats_use_the_training_split_only_and_never_normalize_the_gripper() -> None:
    arrays, spec = _pick_arrays(), get_task("pick")
    split = make_split(arrays.episode_lengths, seed=5)
    stats = compute_bc_stats(arrays, spec, split)
    rows = split.indices("train")
    np.testing.assert_allclose(stats.action.mean, arrays.actions[rows].astype(np.float64).mean(0), rtol=1e-12)
    np.testing.assert_allclose(stats.action.std, arrays.actions[rows].astype(np.float64).std(0), rtol=1e-12)
    assert not np.allclose(stats.action.mean, arrays.actions.astype(np.float64).mean(0), rtol=1e-9)
    assert stats.action.normalized == (False, True, True, True)  # gripper_index 0
    assert stats.proprio[rk.GRIP_VELOCITY].normalized == (False,)
    assert all(all(stats.proprio[k].normalized) for k in spec.proprio_keys if k != rk.GRIP_VELOCITY)
    assert stats.proprio_keys == spec.proprio_keys and stats.num_samples == len(rows)

    normalizer = Normalizer.from_stats(stats)
    actions = torch.from_numpy(arrays.actions)
    normalized = normalizer.normalize_action(actions)
    assert torch.equal(normalized[:, 0], actions[:, 0])  # the ±2 command stays ±2
    mean, std = torch.tensor(stats.action.mean[1:]).float(), torch.tensor(stats.action.std[1:]).float()
    torch.testing.assert_close(normalized[:, 1:], (actions[:, 1:] - mean) / (std + 1e-8))
    proprio = normalizer.normalize_proprio({k: torch.from_numpy(v) for k, v in arrays.proprio.items()})
    assert proprio.shape == (200, 8) and normalizer.proprio_dim == 8
    column = sum(KEY_DIMS[k] for k in spec.proprio_keys[: spec.proprio_keys.index(rk.GRIP_VELOCITY)])
    assert torch.equal(proprio[:, column], torch.from_numpy(arrays.proprio[rk.GRIP_VELOCITY][:, 0]))


def test_split_and_stats_are_rebuilt_bit_for_bit_from_their_saved_form() -> None:
    arrays, spec = _pick_arrays(), get_task("pick")
    split = make_split(arrays.episode_lengths, seed=2)
    stats = compute_bc_stats(arrays, spec, split)
    saved = json.dumps({"split": split.to_dict(), "stats": stats.to_dict()})
    loaded = json.loads(saved)
    rebuilt_split = DataSplit.from_dict(loaded["split"])
    assert compute_bc_stats(arrays, spec, rebuilt_split) == stats == NormStats.from_dict(loaded["stats"])
    assert compute_bc_stats(arrays, spec, make_split(arrays.episode_lengths, seed=2)) == stats
    assert compute_bc_stats(arrays, spec, make_split(arrays.episode_lengths, seed=9)) != stats


def _small_stats() -> NormStats:
    actions = np.array([[2.0, 0.0, 1.0], [-2.0, 2.0, 3.0], [2.0, 4.0, 5.0]])
    proprio = {rk.TOOL_POSITION: actions[:, 1:] * 3, rk.GRIP_VELOCITY: actions[:, :1]}
    return compute_norm_stats(actions, proprio, gripper_index=0)


def test_normalizer_round_trip_and_centered_denormalization() -> None:
    normalizer = Normalizer.from_stats(_small_stats())
    action = torch.tensor([[-2.0, 1.0, 2.0]])
    normalized = normalizer.normalize_action(action)
    torch.testing.assert_close(normalizer.denormalize_action(normalized), action)
    residual = torch.tensor([[0.5, 1.0, -1.0]])
    std = torch.tensor(_small_stats().action.std).float()
    torch.testing.assert_close(
        normalizer.denormalize_action_centered(residual), torch.tensor([[0.5, std[1], -std[2]]])
    )
    obs = {rk.GRIP_VELOCITY: torch.tensor([[2.0]]), rk.TOOL_POSITION: torch.tensor([[6.0, 9.0]])}
    torch.testing.assert_close(normalizer.normalize_proprio(obs), torch.tensor([[0.0, 0.0, 2.0]]))


def test_normalizer_statistics_travel_in_its_state_dict() -> None:
    trained = Normalizer.from_stats(_small_stats())
    state = trained.state_dict()
    assert {"action.mean", "action.std", "action.normalized", "proprio.tool_position.mean"} <= set(state)
    fresh = Normalizer(3, {rk.TOOL_POSITION: 2, rk.GRIP_VELOCITY: 1})
    with pytest.raises(
        RuntimeError, match=r"Normalizer for `action` has no statistics; build it with `Normalizer"
    ):
        fresh.normalize_action(torch.zeros(1, 3))
    fresh.load_state_dict(state)
    x = torch.randn(5, 3)
    torch.testing.assert_close(fresh.normalize_action(x), trained.normalize_action(x))


def test_normalizer_refuses_unknown_keys_and_wrong_sizes() -> None:
    normalizer = Normalizer.from_stats(_small_stats())
    with pytest.raises(RuntimeError, match="no statistics for key `qpos`"):
        normalizer.normalize(rk.QPOS, torch.zeros(1, 3))
    with pytest.raises(RuntimeError, match="observation has no proprioception key `grip_velocity`"):
        normalizer.normalize_proprio({rk.TOOL_POSITION: torch.zeros(1, 2)})
    with pytest.raises(ValueError, match="expected last dim 3"):
        normalizer.normalize_action(torch.zeros(1, 4))


def test_array_stats_validate_and_round_trip() -> None:
    stats = ArrayStats.from_array(np.array([[0.1], [0.7], [0.3]]))
    assert ArrayStats.from_dict(json.loads(json.dumps(stats.to_dict()))) == stats
    with pytest.raises(ValueError, match="one entry per dimension"):
        ArrayStats((0.0,), (1.0, 1.0), (True,))
