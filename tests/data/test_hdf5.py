"""The HDF5 dataset format: round trip, append, crash safety and the errors a user can meet."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import textwrap
from dataclasses import replace
from datetime import datetime
from pathlib import Path

import h5py
import numpy as np
import pytest

from rrlfd import keys as rk
from rrlfd.data import FORMAT_VERSION, DatasetWriter, EpisodeData, open_dataset
from rrlfd.errors import DataError, MissingFileError
from tests.data.synthetic import make_episode, write_dataset

S = 16  # image size: small, the format does not care


def assert_episodes_equal(read: EpisodeData, written: EpisodeData, num_views: int) -> None:
    assert set(read.obs) == set(written.obs)
    for key, values in written.obs.items():
        expected = values.reshape(read.obs[key].shape) if key in rk.IMAGE_KEYS else values
        np.testing.assert_array_equal(read.obs[key], expected)
        assert read.obs[key].dtype == (np.uint8 if key in rk.IMAGE_KEYS else np.float32)
    if rk.DEPTH in read.obs:
        assert read.obs[rk.DEPTH].shape[1:] == (num_views, S, S)
    if rk.RGB in read.obs:
        assert read.obs[rk.RGB].shape[1:] == (num_views, S, S, 3)
    np.testing.assert_array_equal(read.actions, written.actions)
    np.testing.assert_array_equal(read.rewards, written.rewards)
    np.testing.assert_array_equal(read.sim_states, written.sim_states)
    assert (read.actions.dtype, read.rewards.dtype, read.sim_states.dtype) == (
        np.float32,
        np.float32,
        np.float64,
    )
    assert (read.seed, read.success, read.length) == (written.seed, written.success, written.length)
    assert read.attrs == written.attrs


@pytest.mark.parametrize(("task", "num_views"), [("pick", 2), ("door", 1)])
def test_round_trip_streaming_and_whole_episodes(tmp_path: Path, task: str, num_views: int) -> None:
    path = tmp_path / "demos.h5"
    episodes = [make_episode(task, t, S, num_views, seed=i) for i, t in enumerate([7, 12, 5])]
    with DatasetWriter(
        path, task, S, num_views=num_views, camera="vil_camera", expert="script", env_config={"image_size": S}
    ) as writer:
        writer.add_episode(episodes[0])
        for episode in episodes[1:]:  # streamed step by step, with single frames when V = 1
            writer.begin_episode()
            for t in range(episode.length):
                obs = {key: values[t] for key, values in episode.obs.items()}
                obs["ignored_extra_key"] = np.zeros(2)
                writer.add_step(obs, episode.actions[t], float(episode.rewards[t]), episode.sim_states[t])
            assert writer.end_episode(seed=episode.seed, success=episode.success, **episode.attrs) >= 1
        assert writer.num_episodes == 3

    with open_dataset(path, task=task, image_size=S) as reader:
        info = reader.info
        assert (info.format_version, info.task, info.image_size, info.num_views) == (1, task, S, num_views)
        assert (info.camera, info.expert, info.env_config) == ("vil_camera", "script", {"image_size": S})
        assert info.image_key == get_image_key(task) and info.obs_keys[0] == info.image_key
        assert "h5py" in info.package_versions and info.rrlfd_version
        datetime.fromisoformat(info.created)
        assert len(reader) == 3 and reader.episode_lengths == (7, 12, 5)
        assert reader.episode_attrs(1)["length"] == 12
        lazy = [reader.episode(i) for i in range(3)]
        in_ram = reader.load_all()
        partial = reader.episode(2, obs_keys=[info.image_key])
    for read, again, written in zip(lazy, in_ram, episodes, strict=True):
        assert_episodes_equal(read, written, num_views)
        assert_episodes_equal(again, written, num_views)
    assert set(partial.obs) == {info.image_key}

    with h5py.File(path, "r") as h5:
        frames = h5[f"data/demo_0/obs/{info.image_key}"]
        assert frames.chunks == (min(16, len(frames)), 1, *frames.shape[2:]) and frames.compression == "gzip"
        assert h5.id.get_create_plist().get_version()[0] == 0  # superblock v0: no "open for write" flag


def get_image_key(task: str) -> str:
    return rk.DEPTH if task == "pick" else rk.RGB


def test_append_adds_episodes_and_keeps_the_old_ones(tmp_path: Path) -> None:
    path = tmp_path / "demos.h5"
    first = write_dataset(path, "pick", [6, 4], S)
    with h5py.File(path, "r") as h5:
        created = h5.attrs["created"]
    extra = make_episode("pick", 9, S, seed=7)
    with DatasetWriter(path, "pick", S, mode="a") as writer:
        assert writer.add_episode(extra) == 2
    with open_dataset(path) as reader:
        assert reader.episode_lengths == (6, 4, 9)
        for read, written in zip(reader.load_all(), [*first, extra], strict=True):
            assert_episodes_equal(read, written, 1)
    with h5py.File(path, "r") as h5:
        assert h5.attrs["created"] == created


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"task": "bowl"}, "its task is 'pick', not 'bowl'"),
        ({"image_size": 2 * S}, "its image size is 16, not 32"),
        ({"num_views": 2}, "its number of views is 1, not 2"),
        ({"obs_keys": (rk.DEPTH, rk.GRIP_STATE)}, "its list of observation keys is"),
    ],
)
def test_append_to_a_different_dataset_is_refused(tmp_path: Path, kwargs: dict, match: str) -> None:
    path = tmp_path / "demos.h5"
    write_dataset(path, "pick", [3], S)
    args = {"task": "pick", "image_size": S, **kwargs}
    with pytest.raises(DataError, match=match):
        DatasetWriter(path, args.pop("task"), args.pop("image_size"), mode="a", **args)
    with open_dataset(path) as reader:
        assert len(reader) == 1


def test_existing_file_is_not_overwritten_by_default(tmp_path: Path) -> None:
    path = tmp_path / "demos.h5"
    write_dataset(path, "pick", [3], S)
    with pytest.raises(DataError, match="already exists; pass mode='a'"):
        DatasetWriter(path, "pick", S)
    with DatasetWriter(path, "pick", S, mode="w"):
        pass
    with open_dataset(path) as reader:
        assert len(reader) == 0


def _steps(episode: EpisodeData) -> list[tuple[dict, np.ndarray, float, np.ndarray]]:
    return [
        (
            {k: v[t] for k, v in episode.obs.items()},
            episode.actions[t],
            float(episode.rewards[t]),
            episode.sim_states[t],
        )
        for t in range(episode.length)
    ]


def test_bad_input_raises_before_anything_is_written(tmp_path: Path) -> None:
    path = tmp_path / "demos.h5"
    good = make_episode("pick", 5, S, seed=0)
    obs, action, reward, state = _steps(good)[0]
    with DatasetWriter(path, "pick", S) as writer:
        writer.add_episode(good)
        writer.begin_episode()
        writer.add_step(obs, action, reward, state)
        bad_steps = [
            (
                {**obs, rk.DEPTH: np.zeros((S, S + 1), np.uint8)},
                action,
                reward,
                state,
                "frames 'depth': expected",
            ),
            ({**obs, rk.DEPTH: obs[rk.DEPTH].astype(np.float32)}, action, reward, state, "expected uint8"),
            (
                {**obs, rk.TOOL_POSITION: np.zeros(4)},
                action,
                reward,
                state,
                r"tool_position: expected shape \[3\]",
            ),
            (
                {k: v for k, v in obs.items() if k != rk.GRIP_STATE},
                action,
                reward,
                state,
                "no key 'grip_state'",
            ),
            (obs, np.zeros(5), reward, state, r"actions: expected shape \[4\]"),
            (obs, np.full(4, np.nan), reward, state, "must be finite"),
            (obs, action, float("inf"), state, "reward must be finite"),
            (obs, action, reward, np.zeros(2), r"sim_states: expected shape \[13\]"),
        ]
        for bad_obs, bad_action, bad_reward, bad_state, match in bad_steps:
            with pytest.raises(ValueError, match=match):
                writer.add_step(bad_obs, bad_action, bad_reward, bad_state)
        with pytest.raises(ValueError, match="must be a str, int, float or bool"):
            writer.end_episode(seed=1, success=True, source=["not", "a", "string"])
        assert writer.end_episode(seed=1, success=True) == 1  # the buffered step survived the bad input
        with pytest.raises(ValueError, match="one row per action"):
            writer.add_episode(
                EpisodeData(good.obs, good.actions, good.rewards[:-1], good.sim_states, 2, True)
            )
        with pytest.raises(ValueError, match=r"cube_position: expected shape \[3\]"):
            wrong = make_episode("pick", 5, S, seed=3)
            writer.add_episode(replace(wrong, obs={**wrong.obs, rk.CUBE_POSITION: np.zeros((5, 2))}))
        assert writer.num_episodes == 2
    with open_dataset(path) as reader:
        assert reader.episode_lengths == (5, 1)
        assert_episodes_equal(reader.episode(0), good, 1)


_CRASHING_WRITER = textwrap.dedent(
    """
    import sys, time
    from tests.data.synthetic import make_episode
    from rrlfd.data import DatasetWriter

    writer = DatasetWriter(sys.argv[1], "pick", int(sys.argv[2]))
    for seed in range(2):
        writer.add_episode(make_episode("pick", 8, int(sys.argv[2]), seed=seed))
    third = make_episode("pick", 8, int(sys.argv[2]), seed=2)
    writer.begin_episode()
    for t in range(5):
        writer.add_step({k: v[t] for k, v in third.obs.items()}, third.actions[t], 0.0, third.sim_states[t])
    print("mid-episode", flush=True)
    time.sleep(60)
    """
)


def test_a_killed_writer_leaves_every_committed_episode_intact(tmp_path: Path) -> None:
    path = tmp_path / "demos.h5"
    root = Path(__file__).resolve().parents[2]
    proc = subprocess.Popen(
        [sys.executable, "-c", _CRASHING_WRITER, str(path), str(S)],
        cwd=root,
        stdout=subprocess.PIPE,
        text=True,
    )
    try:
        assert proc.stdout is not None and proc.stdout.readline().strip() == "mid-episode"
        with pytest.raises(DataError, match="is open for writing in another process"):
            open_dataset(path)
        proc.send_signal(signal.SIGKILL)
    finally:
        proc.wait(timeout=30)
    assert proc.returncode == -signal.SIGKILL
    expected = [make_episode("pick", 8, S, seed=seed) for seed in range(2)]
    with open_dataset(path, task="pick") as reader:
        assert len(reader) == 2
        for read, written in zip(reader.load_all(), expected, strict=True):
            assert_episodes_equal(read, written, 1)
    with DatasetWriter(path, "pick", S, mode="a") as writer:
        assert writer.add_episode(make_episode("pick", 3, S, seed=9)) == 2
    with open_dataset(path) as reader:
        assert reader.episode_lengths == (8, 8, 3)


def test_an_interrupted_commit_is_ignored_and_removed_on_append(tmp_path: Path) -> None:
    path = tmp_path / "demos.h5"
    write_dataset(path, "pick", [4, 4], S)
    with h5py.File(path, "a") as h5:  # what a writer killed half-way through a commit leaves behind
        h5.create_group("data/_pending_demo_2/obs").create_dataset(
            "depth", data=np.zeros((2, 1, S, S), np.uint8)
        )
    with open_dataset(path) as reader:
        assert len(reader) == 2
    with DatasetWriter(path, "pick", S, mode="a") as writer:
        assert writer.add_episode(make_episode("pick", 6, S, seed=5)) == 2
    with h5py.File(path, "r") as h5:
        assert sorted(h5["data"]) == ["demo_0", "demo_1", "demo_2"]


def test_missing_file_says_how_to_create_one(tmp_path: Path) -> None:
    with pytest.raises(
        MissingFileError, match=r"no dataset at .*nope\.h5; create one with `rrlfd collect --task"
    ):
        open_dataset(tmp_path / "nope.h5")


def test_non_hdf5_and_truncated_files(tmp_path: Path) -> None:
    text = tmp_path / "notes.h5"
    text.write_text("not a dataset\n")
    with pytest.raises(DataError, match=r"notes\.h5 is not an HDF5 file"):
        open_dataset(text)
    path = tmp_path / "demos.h5"
    write_dataset(path, "pick", [6, 6], S)
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])
    with pytest.raises(DataError, match=r"demos\.h5 is a damaged HDF5 file \(truncated or corrupt"):
        open_dataset(path)


def test_corrupt_frame_data_names_the_file_and_episode(tmp_path: Path) -> None:
    path = tmp_path / "demos.h5"
    episodes = [make_episode("pick", 6, S, seed=seed) for seed in range(2)]
    with DatasetWriter(path, "pick", S) as writer:
        for episode in episodes:  # smooth frames, so that the chunks are compressed (noise is stored raw)
            writer.add_episode(
                replace(episode, obs={**episode.obs, rk.DEPTH: np.zeros((6, 1, S, S), np.uint8)})
            )
    with h5py.File(path, "r") as h5:
        chunk = h5["data/demo_1/obs/depth"].id.get_chunk_info(0)
    with path.open("r+b") as f:
        f.seek(chunk.byte_offset)
        f.write(b"\xff" * chunk.size)
    with open_dataset(path) as reader:
        reader.episode(0)
        with pytest.raises(DataError, match=r"demos\.h5: `/data/demo_1` cannot be read"):
            reader.episode(1)


def test_hdf5_file_that_is_not_a_dataset(tmp_path: Path) -> None:
    path = tmp_path / "other.h5"
    with h5py.File(path, "w") as h5:
        h5.create_dataset("x", data=np.arange(3))
    with pytest.raises(DataError, match="is an HDF5 file but not an rrlfd dataset"):
        open_dataset(path)


@pytest.mark.parametrize(
    ("damage", "match"),
    [
        (
            lambda h5: h5["data/demo_1/obs"].__delitem__(rk.GRIP_STATE),
            r"`data/demo_1/obs/grip_state` is missing",
        ),
        (lambda h5: h5["data/demo_0"].__delitem__("actions"), r"`data/demo_0/actions` is missing"),
        (lambda h5: h5["data/demo_0"].attrs.__delitem__("seed"), r"`data/demo_0` has no `seed` attribute"),
        (lambda h5: h5.attrs.__delitem__("image_size"), r"the root attribute `image_size` is missing"),
    ],
)
def test_missing_keys_name_the_file_and_the_key(tmp_path: Path, damage, match: str) -> None:  # noqa: ANN001
    path = tmp_path / "demos.h5"
    write_dataset(path, "pick", [3, 3], S)
    with h5py.File(path, "a") as h5:
        damage(h5)
    with pytest.raises(DataError, match=rf"demos\.h5: {match}"):
        open_dataset(path)


def test_newer_format_version_is_refused(tmp_path: Path) -> None:
    path = tmp_path / "demos.h5"
    write_dataset(path, "pick", [3], S)
    with h5py.File(path, "a") as h5:
        h5.attrs["format_version"] = FORMAT_VERSION + 1
    with pytest.raises(DataError, match="format_version 2, newer than the 1 this rrlfd reads; upgrade rrlfd"):
        open_dataset(path)


def test_task_and_image_size_must_match_the_request(tmp_path: Path) -> None:
    path = tmp_path / "demos.h5"
    write_dataset(path, "pick", [3], S)
    with pytest.raises(DataError, match="holds demonstrations of task 'pick', not 'bowl'"):
        open_dataset(path, task="bowl")
    with pytest.raises(DataError, match="has 16 px frames, not the 84 px asked for"):
        open_dataset(path, task="pick", image_size=84)
    with open_dataset(path, task="rrlfd/UR5Pick-v0", image_size=S) as reader:
        assert json.loads(json.dumps(reader.info.env_config)) == {}


@pytest.mark.parametrize(("compression", "frames_per_chunk"), [("lzf", 1), ("none", 4), ("gzip", 100)])
def test_frame_filters_and_chunking_round_trip(
    tmp_path: Path, compression: str, frames_per_chunk: int
) -> None:
    path = tmp_path / "demos.h5"
    episode = make_episode("door", 6, S, seed=1)
    with DatasetWriter(path, "door", S, compression=compression, frames_per_chunk=frames_per_chunk) as writer:  # type: ignore[arg-type]
        writer.add_episode(episode)
    with h5py.File(path, "r") as h5:
        frames = h5["data/demo_0/obs/rgb"]
        assert frames.compression == (None if compression == "none" else compression)
        assert frames.chunks == (min(frames_per_chunk, 6), 1, S, S, 3)
    with open_dataset(path) as reader:
        assert_episodes_equal(reader.episode(0), episode, 1)
    with pytest.raises(ValueError, match="`compression` must be 'gzip', 'lzf' or 'none'"):
        DatasetWriter(tmp_path / "other.h5", "door", S, compression="zstd")  # type: ignore[arg-type]
