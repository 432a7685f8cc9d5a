"""Export to Minari: read back with Minari's loader (actions, rewards, frames, states), and re-ingested."""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import pytest

from rrlfd import keys as rk
from rrlfd.data import open_dataset
from rrlfd.data.collect import CollectConfig, collect_demos
from rrlfd.data.export import MinariExportConfig, export_minari
from rrlfd.data.ingest import HandDapgIngestConfig, ingest_hand_dapg
from rrlfd.data.ingest_minari import MinariIngestConfig, ingest_minari, minari_datasets_path
from rrlfd.errors import ConfigError, DataError
from tests.data.test_ingest import v1_door_rollout, write_hand_dapg_pickle

S = 16


def load_minari(root: Path, dataset_id: str):  # noqa: ANN201 (minari.MinariDataset)
    import minari

    with minari_datasets_path(root):
        return minari.load_dataset(dataset_id)


def assert_same_episodes(path_a: Path, path_b: Path) -> None:
    with open_dataset(path_a) as a, open_dataset(path_b) as b:
        assert len(a) == len(b) and a.info.num_views == b.info.num_views
        for one, two in zip(a.load_all(), b.load_all(), strict=True):
            for key in one.obs:
                np.testing.assert_array_equal(one.obs[key], two.obs[key], err_msg=key)
            np.testing.assert_array_equal(one.actions, two.actions)
            np.testing.assert_array_equal(one.rewards, two.rewards)
            np.testing.assert_allclose(one.sim_states, two.sim_states, rtol=0, atol=1e-12)
            assert (one.seed, one.success) == (two.seed, two.success)


def test_export_ur5_multiview_round_trip(tmp_path: Path) -> None:
    source = tmp_path / "pick.h5"
    collect_demos(
        CollectConfig(task="pick", episodes=2, out=source, image_size=S, viewpoints=2, max_episode_steps=100),
        progress=False,
    )
    root = tmp_path / "minari"
    summary = export_minari(
        MinariExportConfig(source, "rrlfd/pick/scripted-v0", datasets_path=root), progress=False
    )
    assert (summary.episodes, summary.format) == (2, "minari")
    assert os.environ.get("MINARI_DATASETS_PATH") != str(root.resolve())

    dataset = load_minari(root, "rrlfd/pick/scripted-v0")
    assert dataset.total_episodes == 2 and dataset.total_steps == summary.steps
    meta = dataset.storage.metadata
    assert meta["rrlfd"]["task"] == "pick" and meta["algorithm_name"] == "scripted"
    assert meta["rrlfd"]["env_config"] == {"image_size": S, "camera": "mime"}
    episode_meta = list(dataset.storage.get_episode_metadata(range(2)))
    with open_dataset(source) as reader:
        for index, exported in enumerate(dataset.iterate_episodes()):
            stored = reader.episode(index)
            length = stored.length
            assert len(exported) == length
            np.testing.assert_array_equal(exported.actions, stored.actions)
            np.testing.assert_array_equal(exported.rewards, stored.rewards)
            frames = exported.observations[rk.DEPTH]
            assert frames.shape == (length + 1, 2, S, S) and frames.dtype == np.uint8
            np.testing.assert_array_equal(frames[:-1], stored.obs[rk.DEPTH])  # lossless
            np.testing.assert_array_equal(
                exported.observations[rk.TOOL_POSITION][:-1], stored.obs[rk.TOOL_POSITION]
            )
            np.testing.assert_array_equal(exported.infos["sim_state"][:-1], stored.sim_states)
            # UR5's sparse reward is 1 exactly on success steps, so the recomputed flags must agree with it.
            np.testing.assert_array_equal(exported.infos["success"][1:], stored.rewards > 0)
            assert exported.truncations[-1] and not exported.terminations.any()
            assert episode_meta[index]["seed"] == stored.seed
            assert json.loads(episode_meta[index]["viewpoints"]) == stored.attrs["viewpoints"]

    # Minari's own episode sampling works on the export, and ingesting it back gives the original file.
    assert len(list(dataset.sample_episodes(1))) == 1
    back = tmp_path / "back.h5"
    ingest_minari(
        MinariIngestConfig("rrlfd/pick/scripted-v0", "pick", back, image_size=S, datasets_path=root)
    )
    assert_same_episodes(source, back)

    with pytest.raises(DataError, match="already exists"):
        export_minari(
            MinariExportConfig(source, "rrlfd/pick/scripted-v0", datasets_path=root), progress=False
        )
    with pytest.raises(ConfigError, match="is not a Minari dataset id"):
        MinariExportConfig(source, "no version")
    with pytest.raises(ConfigError, match="has 2 episodes"):
        export_minari(MinariExportConfig(source, "rrlfd/pick/x-v0", datasets_path=root, episodes=(3,)))


def test_export_adroit_round_trip(tmp_path: Path) -> None:
    pickle_path = write_hand_dapg_pickle(
        tmp_path / "door-v0_demos.pickle", [v1_door_rollout(steps=25, seed=8)]
    )
    source = tmp_path / "door.h5"
    ingest_hand_dapg(HandDapgIngestConfig(pickle_path, "door", source, image_size=S), progress=False)
    root = tmp_path / "minari"
    export_minari(MinariExportConfig(source, "rrlfd/door/synthetic-v1", datasets_path=root), progress=False)

    dataset = load_minari(root, "rrlfd/door/synthetic-v1")
    (exported,) = list(dataset.iterate_episodes())
    with open_dataset(source) as reader:
        stored = reader.episode(0)
    frames = exported.observations[rk.RGB]
    assert frames.shape == (26, S, S, 3)  # one view: the env's own frame layout
    np.testing.assert_array_equal(frames[:-1], stored.obs[rk.RGB][:, 0])
    np.testing.assert_array_equal(exported.observations[rk.FULL_STATE][:-1], stored.obs[rk.FULL_STATE])
    np.testing.assert_array_equal(exported.actions, stored.actions)
    # The final observation is the state after the last action: the hinge moved on from the last stored one.
    assert exported.observations[rk.QPOS].shape == (26, 28)
    assert not np.array_equal(exported.observations[rk.QPOS][-1], stored.obs[rk.QPOS][-1])
    assert exported.infos["success"].dtype == bool and not exported.infos["success"].any()

    back = tmp_path / "back.h5"
    summary = ingest_minari(
        MinariIngestConfig(str(root / "rrlfd/door/synthetic-v1"), "door", back, image_size=S)
    )
    assert summary.recorded_success == 0
    assert_same_episodes(source, back)
