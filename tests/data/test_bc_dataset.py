"""BC samples, and DataLoaders that are reproducible from their seed whatever the number of workers."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import torch

from rrlfd import keys as rk
from rrlfd.data import (
    BCDataConfig,
    BCDataset,
    DemoArrays,
    EpisodeData,
    crop_margin,
    gripper_labels,
    make_bc_dataloaders,
    make_split,
    offset_indices,
    open_dataset,
    preprocess_frames,
)
from rrlfd.envs import get_task
from rrlfd.errors import ConfigError, DataError
from tests.data.synthetic import make_episode, write_dataset

S = 32  # margin round(32·16/240) = 2, crop 30
LENGTHS = [30, 45, 25]


@pytest.fixture(scope="module")
def pick_episodes() -> list[EpisodeData]:
    return [make_episode("pick", t, S, num_views=2, seed=i, close_at=t // 2) for i, t in enumerate(LENGTHS)]


def _stack(episode: EpisodeData, t: int, view: int) -> np.ndarray:
    """Depth frames t − 2, t − 1, t of one view, the first frame repeated: [3, S, S]."""
    return episode.obs[rk.DEPTH][[max(t - 2, 0), max(t - 1, 0), t], view]


def test_a_pick_sample_has_every_batch_key_with_its_shape(pick_episodes: list[EpisodeData]) -> None:
    spec, cfg = get_task("pick"), BCDataConfig()
    train = BCDataset(pick_episodes, spec, cfg, "train")
    sample = train[0]
    assert set(sample) == {
        rk.BATCH_IMAGE,
        rk.BATCH_PROPRIO,
        rk.BATCH_ACTION,
        rk.BATCH_GRIP_LABEL,
        rk.BATCH_RAW_ACTION,
    }
    assert sample[rk.BATCH_IMAGE].shape == (3, 30, 30) and sample[rk.BATCH_IMAGE].dtype == torch.float32
    assert sample[rk.BATCH_IMAGE].min() >= -1 and sample[rk.BATCH_IMAGE].max() <= 1
    assert sample[rk.BATCH_PROPRIO].shape == (8,) and sample[rk.BATCH_PROPRIO].dtype == torch.float32
    assert sample[rk.BATCH_ACTION].shape == (4, 3) and sample[rk.BATCH_ACTION].dtype == torch.float32
    assert sample[rk.BATCH_GRIP_LABEL].shape == (4,) and sample[rk.BATCH_GRIP_LABEL].dtype == torch.int64
    assert sample[rk.BATCH_RAW_ACTION].shape == (4,)
    assert len(train) + len(BCDataset(pick_episodes, spec, cfg, "val")) == sum(LENGTHS)


def test_targets_labels_and_proprio_of_a_sample(pick_episodes: list[EpisodeData]) -> None:
    spec, cfg = get_task("pick"), BCDataConfig(augment=False)
    train = BCDataset(pick_episodes, spec, cfg, "train")
    episode, t = pick_episodes[1], 40  # global step 70: near the end, so the offsets clamp
    sample = train[int(np.flatnonzero(train.indices == LENGTHS[0] + t)[0])]
    stats = train.stats
    mean, std = np.asarray(stats.action.mean, np.float32), np.asarray(stats.action.std, np.float32)
    rows = offset_indices(episode.length, cfg.target_offsets)[t]
    np.testing.assert_array_equal(rows, [40, 44, 44, 44])
    expected = (episode.actions[rows] - mean) / (std + np.float32(1e-8))
    np.testing.assert_allclose(sample[rk.BATCH_ACTION].numpy(), expected[:, 1:], rtol=1e-6)
    np.testing.assert_array_equal(sample[rk.BATCH_RAW_ACTION].numpy(), episode.actions[t])
    labels = gripper_labels(episode.obs[rk.GRIP_VELOCITY][:, 0], cfg.target_offsets)[t]
    np.testing.assert_array_equal(sample[rk.BATCH_GRIP_LABEL].numpy(), labels)
    assert sample[rk.BATCH_PROPRIO][1] == episode.obs[rk.GRIP_VELOCITY][t, 0]  # never normalized: ±2
    tool = (
        episode.obs[rk.TOOL_POSITION][t] - np.asarray(stats.proprio[rk.TOOL_POSITION].mean, np.float32)
    ) / (np.asarray(stats.proprio[rk.TOOL_POSITION].std, np.float32) + np.float32(1e-8))
    np.testing.assert_allclose(sample[rk.BATCH_PROPRIO][5:].numpy(), tool, rtol=1e-5)


def test_labels_follow_the_options(pick_episodes: list[EpisodeData]) -> None:
    spec = get_task("pick")
    from_action = BCDataset(
        pick_episodes, spec, BCDataConfig(grip_action_from_state=False, early_closing=False)
    )
    episode = pick_episodes[0]
    t = episode.length // 2  # the command closes here, the observed state one step later
    sample = from_action[t]
    assert sample[rk.BATCH_GRIP_LABEL][0] == 1
    from_state = BCDataset(pick_episodes, spec, BCDataConfig(early_closing=False))
    assert from_state[t][rk.BATCH_GRIP_LABEL][0] == 0 and from_state[t + 1][rk.BATCH_GRIP_LABEL][0] == 1


def test_training_without_augmentation_is_the_eval_preprocessing(pick_episodes: list[EpisodeData]) -> None:
    spec, cfg = get_task("pick"), BCDataConfig(augment=False, random_view=False)
    train = BCDataset(pick_episodes, spec, cfg, "train")
    for position in (0, 1, 31, 77):
        step = int(train.indices[position])
        episode_index = int(np.searchsorted(np.cumsum(LENGTHS), step, side="right"))
        t = step - sum(LENGTHS[:episode_index])
        stack = _stack(pick_episodes[episode_index], t, view=0)
        expected = preprocess_frames(stack, rk.DEPTH, crop_margin(S))[0]
        assert torch.equal(train[position][rk.BATCH_IMAGE], expected)


def test_training_samples_use_random_views_and_augmentation_validation_does_not(
    pick_episodes: list[EpisodeData],
) -> None:
    spec = get_task("pick")
    cfg = BCDataConfig(augment=False)
    train = BCDataset(pick_episodes, spec, cfg, "train")
    step = int(train.indices[5])
    views = {
        v: preprocess_frames(_stack(pick_episodes[0], step, v), rk.DEPTH, crop_margin(S))[0] for v in (0, 1)
    }
    seen = {
        next(v for v, img in views.items() if torch.equal(train[(5, seed)][rk.BATCH_IMAGE], img))
        for seed in range(20)
    }
    assert seen == {0, 1}

    augmented = BCDataset(pick_episodes, spec, BCDataConfig(), "train")
    assert torch.equal(augmented[(5, 123)][rk.BATCH_IMAGE], augmented[(5, 123)][rk.BATCH_IMAGE])
    assert not torch.equal(augmented[(5, 123)][rk.BATCH_IMAGE], augmented[(5, 124)][rk.BATCH_IMAGE])

    val = BCDataset(pick_episodes, spec, BCDataConfig(), "val")
    step = int(val.indices[0]) - LENGTHS[0] - LENGTHS[1]
    expected = preprocess_frames(_stack(pick_episodes[2], step, 0), rk.DEPTH, crop_margin(S))[0]
    assert torch.equal(val[(0, 1)][rk.BATCH_IMAGE], expected) and torch.equal(
        val[(0, 2)][rk.BATCH_IMAGE], expected
    )
    noisy_val = BCDataset(pick_episodes, spec, BCDataConfig(augment_val=True), "val")
    assert not torch.equal(noisy_val[(0, 1)][rk.BATCH_IMAGE], expected)


def test_an_adroit_sample_has_rgb_channels_and_no_gripper_label() -> None:
    spec = get_task("door")
    episodes = [make_episode("door", 12, S, seed=i) for i in range(2)]
    sample = BCDataset(episodes, spec, BCDataConfig(target_offsets=(0, 5)))[3]
    assert rk.BATCH_GRIP_LABEL not in sample
    assert sample[rk.BATCH_IMAGE].shape == (9, 30, 30)
    assert sample[rk.BATCH_ACTION].shape == (2, 28) and sample[rk.BATCH_PROPRIO].shape == (28 + 28 + 3 + 41,)


def _batches(loader, count: int) -> list[dict[str, torch.Tensor]]:  # noqa: ANN001
    out = []
    for batch in loader:
        out.append(batch)
        if len(out) == count:
            break
    return out


def _assert_same(first: list, second: list) -> None:
    assert len(first) == len(second)
    for a, b in zip(first, second, strict=True):
        assert a.keys() == b.keys()
        for key in a:
            assert torch.equal(a[key], b[key]), key


def test_dataloaders_from_a_file_are_reproducible_with_workers(tmp_path: Path) -> None:
    path = tmp_path / "demos.h5"
    write_dataset(path, "pick", LENGTHS, S, num_views=2)
    cfg = BCDataConfig(split_seed=1)
    train, val, stats, split = make_bc_dataloaders(path, "pick", cfg, batch_size=16, num_workers=2, seed=3)
    two_workers = _batches(train, 3)
    train_again, *_ = make_bc_dataloaders(path, "pick", cfg, batch_size=16, num_workers=0, seed=3)
    _assert_same(two_workers, _batches(train_again, 3))
    other_seed, *_ = make_bc_dataloaders(path, "pick", cfg, batch_size=16, num_workers=0, seed=4)
    assert not torch.equal(two_workers[0][rk.BATCH_IMAGE], _batches(other_seed, 1)[0][rk.BATCH_IMAGE])
    second_epoch = _batches(train, 1)  # the sampler moves on: a new order and new augmentations
    assert not torch.equal(second_epoch[0][rk.BATCH_IMAGE], two_workers[0][rk.BATCH_IMAGE])
    assert len(train) == (sum(LENGTHS) - 5) // 16  # drop_last
    assert sum(len(b[rk.BATCH_ACTION]) for b in val) == 5  # round(0.05 · 100)
    _assert_same(list(val), list(val))

    with open_dataset(path) as reader:
        arrays = DemoArrays.from_reader(reader, get_task("pick"))
    assert split == make_split(arrays.episode_lengths, seed=1)
    _, _, stats_again, _ = make_bc_dataloaders(path, "pick", BCDataConfig(), 16, data_split=split)
    assert stats_again == stats


def test_make_bc_dataloaders_checks_its_inputs(tmp_path: Path) -> None:
    path = tmp_path / "demos.h5"
    write_dataset(path, "pick", [10, 10], S)
    with pytest.raises(DataError, match="has 32 px frames, not the 84 px asked for"):
        make_bc_dataloaders(path, "pick", BCDataConfig(), 8, image_size=84)
    with pytest.raises(DataError, match="holds demonstrations of task 'pick', not 'push'"):
        make_bc_dataloaders(path, "push", BCDataConfig(), 8)
    wrong_split = make_split([10, 11])
    with pytest.raises(DataError, match="the saved split was made for 2 episodes"):
        make_bc_dataloaders(path, "pick", BCDataConfig(), 8, data_split=wrong_split)
    _, val, _, split = make_bc_dataloaders(path, "pick", BCDataConfig(max_episodes=1, val_size=3), 4)
    assert split.episode_lengths == (10,) and len(val.dataset) == 3


@pytest.mark.parametrize(
    ("field", "value", "match"),
    [
        ("num_frames", 0, "`num_frames` must be at least 1; got 0"),
        ("crop_margin", -1, "`crop_margin` must be non-negative"),
        ("target_offsets", (), "`target_offsets` must be non-empty"),
        ("max_translation_fraction", 1.5, "`max_translation_fraction` in"),
        ("max_episodes", 0, "`max_episodes` must be at least 1"),
        ("val_size", 0.0, "`val_size` must be positive"),
    ],
)
def test_config_validation(field: str, value: object, match: str) -> None:
    with pytest.raises(ConfigError, match=match):
        replace(BCDataConfig(), **{field: value})
