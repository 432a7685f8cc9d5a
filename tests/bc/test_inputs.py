"""BC input ablations (``BCDataConfig.inputs``): images only, robot proprioception, or robot + full state.

A ``none``/``full`` run must carry its keys through the dataset, the statistics, the network, the checkpoint's
observation spec and the loaded policy; runs and configs from before the setting are ``robot``.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from rrlfd import keys as rk
from rrlfd.bc import BCConfig, bc_input_keys, load_bc_policy, rebuild_norm_stats, train_bc
from rrlfd.data import BCDataConfig, BCDataset, DemoArrays, NormStats, make_bc_dataloaders, open_dataset
from rrlfd.envs import get_task, make_env
from rrlfd.errors import ConfigError
from rrlfd.runs import read_json, read_yaml, write_yaml
from tests.bc.test_trainer import IMAGE_SIZE, tiny
from tests.data.synthetic import KEY_DIMS, make_episode, write_dataset

PICK = get_task("pick")
ROBOT_DIM = sum(KEY_DIMS[key] for key in PICK.proprio_keys)  # grip state, grip velocity, velocity, tool: 8
FULL_DIM = ROBOT_DIM + KEY_DIMS[rk.CUBE_POSITION]


def _env_obs(task: str, image_size: int, policy_reset: object | None = None) -> dict[str, np.ndarray]:
    """A batch of one real FrameStack observation of ``task`` (``policy_reset`` checks the env first)."""
    env = make_env(task, image_size=image_size, frame_stack=3)
    try:
        if policy_reset is not None:
            policy_reset(env)  # type: ignore[operator]
        obs, _ = env.reset(seed=0)
    finally:
        env.close()
    return {key: np.asarray(value)[None] for key, value in obs.items()}


def _checkpoint(run: Path) -> dict:
    return read_json(run / "checkpoints" / "last.json")


def test_images_only_run_has_no_proprioception(pick_data: Path, tmp_path: Path) -> None:
    run = tmp_path / "run"
    train_bc(tiny(epochs=1, data_inputs="none"), pick_data, run, progress=False)
    meta = _checkpoint(run)
    assert meta["network"]["proprio_dim"] == 0
    assert meta["observation"]["proprio_keys"] == [] and meta["observation"]["proprio_dims"] == []
    assert meta["norm_stats"]["proprio_keys"] == [] and meta["config"]["data"]["inputs"] == "none"

    policy = load_bc_policy(run, checkpoint="last")
    obs = _env_obs("pick", IMAGE_SIZE, policy.reset)
    images_only = {rk.DEPTH: obs[rk.DEPTH]}  # reads no other key
    out = policy.base_outputs(images_only)
    assert out.proprio.shape == (1, 0) and out.env_action.shape == (1, PICK.action_dim)
    assert torch.equal(policy.base_outputs(obs).env_action, out.env_action)


def test_full_state_run_reads_the_object_positions(pick_data: Path, tmp_path: Path) -> None:
    run = tmp_path / "run"
    train_bc(tiny(epochs=1, data_inputs="full"), pick_data, run, progress=False)
    meta = _checkpoint(run)
    keys = [*PICK.proprio_keys, rk.CUBE_POSITION]
    assert list(bc_input_keys(PICK, "full")) == keys
    assert meta["network"]["proprio_dim"] == FULL_DIM
    assert (
        meta["observation"]["proprio_keys"] == keys and sum(meta["observation"]["proprio_dims"]) == FULL_DIM
    )
    stored = NormStats.from_dict(meta["norm_stats"])
    assert list(stored.proprio_keys) == keys and rebuild_norm_stats(run) == stored

    policy = load_bc_policy(run, checkpoint="last")
    obs = _env_obs("pick", IMAGE_SIZE, policy.reset)  # make_env's UR5 observation has `cube_position`
    out = policy.base_outputs(obs)
    assert out.proprio.shape == (1, FULL_DIM)
    moved = {**obs, rk.CUBE_POSITION: obs[rk.CUBE_POSITION] + 0.1}
    moved_proprio = policy.base_outputs(moved).proprio
    assert torch.equal(moved_proprio[:, :ROBOT_DIM], out.proprio[:, :ROBOT_DIM])
    assert not torch.equal(moved_proprio[:, ROBOT_DIM:], out.proprio[:, ROBOT_DIM:])


def test_full_state_on_adroit_adds_the_state_vector(tmp_path: Path) -> None:
    door = get_task("door")
    data = tmp_path / "door.h5"
    write_dataset(data, "door", [12, 12, 12], IMAGE_SIZE)
    run = tmp_path / "run"
    train_bc(tiny(epochs=1, data_inputs="full"), data, run, progress=False)
    full_dim = sum(KEY_DIMS[key] for key in (*door.proprio_keys, rk.FULL_STATE))
    meta = _checkpoint(run)
    assert meta["network"]["proprio_dim"] == full_dim
    assert meta["observation"]["proprio_keys"] == [*door.proprio_keys, rk.FULL_STATE]
    policy = load_bc_policy(run, checkpoint="last")
    out = policy.base_outputs(_env_obs("door", IMAGE_SIZE, policy.reset))
    assert out.proprio.shape == (1, full_dim)


def test_dataset_samples_follow_the_inputs() -> None:
    episodes = [make_episode("pick", 10, 16, seed=s) for s in range(2)]
    none = BCDataset(episodes, PICK, BCDataConfig(inputs="none"))
    assert rk.BATCH_PROPRIO not in none[0] and rk.BATCH_GRIP_LABEL in none[0]  # labels still from state
    assert none.stats.proprio_keys == ()
    full = BCDataset(episodes, PICK, BCDataConfig(inputs="full"))
    assert full[0][rk.BATCH_PROPRIO].shape == (FULL_DIM,)
    assert full.stats.proprio_keys == (*PICK.proprio_keys, rk.CUBE_POSITION)


def test_configs_and_runs_without_inputs_are_robot(pick_data: Path, tmp_path: Path) -> None:
    stored = tiny().to_dict()
    del stored["data"]["inputs"]
    assert BCConfig.from_dict(stored).data.inputs == "robot" and BCConfig().data.inputs == "robot"

    run = tmp_path / "run"
    train_bc(tiny(), pick_data, run, progress=False, max_epochs_this_call=1)
    config = read_yaml(run / "config.yaml")
    del config["config"]["data"]["inputs"]  # a run written before the setting existed
    write_yaml(run / "config.yaml", config)
    resumed = train_bc(tiny(), pick_data, run, progress=False)
    assert resumed["resumed"] and resumed["finished"]
    assert _checkpoint(run)["observation"]["proprio_keys"] == list(PICK.proprio_keys)
    with pytest.raises(ConfigError, match="holds a different run"):
        train_bc(tiny(data_inputs="none"), pick_data, run, progress=False)


def test_bad_inputs_are_clear_errors(tmp_path: Path) -> None:
    with pytest.raises(
        ConfigError, match=r"`inputs` must be one of \('robot', 'none', 'full'\); got 'objects'"
    ):
        BCDataConfig(inputs="objects")  # type: ignore[arg-type]
    with pytest.raises(ConfigError, match="`inputs` must be one of"):
        bc_input_keys(PICK, "objects")
    old = tmp_path / "old.h5"  # demos recorded without the object positions
    write_dataset(old, "pick", [10, 10], 16, obs_keys=(rk.DEPTH, *PICK.proprio_keys))
    message = (
        "no full-state key `cube_position`.*re-collect the demos with a current rrlfd or use `inputs` 'robot'"
    )
    with pytest.raises(ConfigError, match=message):
        make_bc_dataloaders(old, "pick", BCDataConfig(inputs="full"), 4)
    with pytest.raises(ConfigError, match=message):
        train_bc(tiny(data_inputs="full"), old, tmp_path / "run", progress=False)
    assert not (tmp_path / "run").exists()
    with open_dataset(old) as reader:
        assert DemoArrays.from_reader(reader, PICK, inputs="robot").proprio.keys() == set(PICK.proprio_keys)
