"""BCPolicy: save -> load -> identical actions, training-time preprocessing, batch interface, mismatch errors,
the std floor at evaluation, and the stored checkpoint artifact (backward compatibility of the format).

Regenerate the artifact (only when the format changes on purpose, with a new ``BC_FORMAT_VERSION``):
``python -m tests.bc.test_policy``.
"""

from __future__ import annotations

import dataclasses
import shutil
from pathlib import Path

import numpy as np
import pytest
import torch

from rrlfd import keys as rk
from rrlfd.bc import (
    ActionSpec,
    BCNetwork,
    BCPolicy,
    ObservationSpec,
    load_bc_checkpoint,
    load_bc_policy,
    save_bc_checkpoint,
    train_bc,
)
from rrlfd.checkpoint import load_state
from rrlfd.data import BCDataset, DatasetWriter, DemoArrays, compute_norm_stats, open_dataset
from rrlfd.envs import get_task, make_env
from rrlfd.errors import DataError, MissingFileError
from tests.bc.test_trainer import IMAGE_SIZE, episode_obs, tiny
from tests.data.synthetic import make_episode

ARTIFACT = Path(__file__).resolve().parents[1] / "testdata" / "bc_checkpoint"
ARTIFACT_SIZE = 48


@pytest.fixture(scope="module")
def bc_run(pick_data: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    run = tmp_path_factory.mktemp("bc") / "run"
    train_bc(tiny(), pick_data, run, progress=False)
    return run


def test_saved_policy_acts_like_the_trained_network(bc_run: Path, pick_data: Path) -> None:  # noqa: F811
    policy = load_bc_policy(bc_run, checkpoint="last")
    # The same weights straight from the training state, without the checkpoint files.
    state = load_state(bc_run / "train_state.pt")
    network = BCNetwork(**policy.metadata["network"])
    network.load_state_dict(state["network"])
    twin = BCPolicy(network, policy.stats, policy.observation, policy.action, "pick")
    obs, _ = episode_obs(pick_data, 1, policy.observation.proprio_keys)
    a, b = policy.base_outputs(obs), twin.base_outputs(obs)
    for x, y in zip(a, b, strict=True):
        assert torch.equal(x, y)
    again = load_bc_policy(bc_run, checkpoint="last")
    single = {key: value[7] for key, value in obs.items()}
    assert np.array_equal(again.act(single), policy.act(single))
    assert policy.act(single).dtype == np.float32 and policy.act(single).shape == (4,)


def test_preprocessing_is_exactly_the_validation_samples(bc_run: Path, pick_data: Path) -> None:  # noqa: F811
    policy = load_bc_policy(bc_run)
    spec = get_task("pick")
    cfg = dataclasses.replace(tiny().data, augment=False)
    with open_dataset(pick_data) as reader:
        arrays = DemoArrays.from_reader(reader, spec)
    samples = {}  # global step -> its sample, from the validation and the (unaugmented) training split
    for part in ("train", "val"):
        dataset = BCDataset(arrays, spec, cfg, part, stats=policy.stats)
        samples |= {int(step): (dataset, position) for position, step in enumerate(dataset.indices)}
    obs, _ = episode_obs(pick_data, 0, spec.proprio_keys)
    image, proprio = policy.preprocess(obs)
    for step in (0, 1, 5, 40):  # the first steps repeat the first frame, as FrameStack does
        dataset, position = samples[step]
        sample = dataset[position]
        assert torch.equal(image[step], sample[rk.BATCH_IMAGE])
        assert proprio is not None and torch.equal(proprio[step], sample[rk.BATCH_PROPRIO])


def test_base_outputs_for_the_residual(bc_run: Path, pick_data: Path) -> None:  # noqa: F811
    policy = load_bc_policy(bc_run)
    obs, _ = episode_obs(pick_data, 0, policy.observation.proprio_keys)
    batch = {key: value[:5] for key, value in obs.items()}
    out = policy.base_outputs(batch)
    assert out.base_action.shape == (5, 4) and out.env_action.shape == (5, 4)
    assert out.features.shape == (5, policy.feature_dim) == (5, 256) and out.proprio.shape == (5, 8)
    assert set(out.base_action[:, 0].tolist()) <= {-2.0, 2.0}
    assert torch.equal(out.env_action[:, 0], out.base_action[:, 0])  # the gripper is never normalized
    std, mean = policy.action_std, policy.normalizer.action.mean
    assert std[0] == 1.0 and torch.equal(std[1:], policy.normalizer.action.std[1:])
    low, high = torch.tensor(policy.action.low), torch.tensor(policy.action.high)
    expected = torch.clamp(out.base_action[:, 1:] * std[1:] + mean[1:], low[1:], high[1:])
    assert torch.allclose(out.env_action[:, 1:], expected)
    single = policy.base_outputs({key: value[2] for key, value in obs.items()})
    assert single.features.shape == (1, 256)
    assert torch.allclose(single.features[0], out.features[2], atol=1e-5)
    assert torch.allclose(single.base_action[0], out.base_action[2], atol=1e-5)


def test_mismatches_are_rejected_naming_both_values(bc_run: Path, tmp_path: Path) -> None:
    with pytest.raises(DataError, match="trained on task 'pick', not 'bowl'"):
        load_bc_policy(bc_run, task="bowl")
    with pytest.raises(DataError, match="trained on 32 px frames, but the env renders 64 px"):
        load_bc_policy(bc_run, image_size=64)
    with pytest.raises(MissingFileError, match="no BC run at"):
        load_bc_policy(tmp_path / "nothing")
    with pytest.raises(MissingFileError, match="does not exist"):
        load_bc_policy(bc_run, checkpoint="epoch_7")
    policy = load_bc_policy(bc_run)
    env = make_env("pick", image_size=16, frame_stack=3)
    try:
        with pytest.raises(
            DataError, match=r"is \[3, 16, 16\], but the BC policy was trained on \[3, 32, 32\]"
        ):
            policy.reset(env)
    finally:
        env.close()
    env = make_env("pick", image_size=IMAGE_SIZE)  # no frame stack
    try:
        with pytest.raises(DataError, match=r"is \[32, 32\].*frame_stack=3"):
            policy.reset(env)
    finally:
        env.close()
    obs = {rk.DEPTH: np.zeros((3, 32, 32), np.uint8)}
    with pytest.raises(DataError, match="no proprioception key `grip_state`"):
        policy.act(obs)
    # A run directory whose run.json does not match its checkpoint.
    broken = tmp_path / "broken"
    shutil.copytree(bc_run, broken)
    (broken / "run.json").write_text('{"kind": "bc", "task": "push", "env": {"image_size": 32}}')
    with pytest.raises(DataError, match="names task 'push', but best was trained on 'pick'"):
        load_bc_policy(broken)


def test_std_floor_keeps_a_never_varying_input_finite(tmp_path: Path) -> None:
    """A proprio dimension constant in the demos (σ = 0) is only centred with the cpu/tiny presets."""
    path = tmp_path / "flat.h5"
    episodes = [make_episode("pick", 24, 32, seed=s) for s in range(2)]
    for episode in episodes:
        episode.obs[rk.GRIP_STATE][:] = 0.25  # never varies
    with DatasetWriter(path, "pick", 32) as writer:
        for episode in episodes:
            writer.add_episode(episode)
    floored, original = tmp_path / "floored", tmp_path / "original"
    train_bc(tiny(epochs=1), path, floored, progress=False)
    train_bc(tiny(epochs=1, data_proprio_std_floor=None), path, original, progress=False)
    obs = {key: episodes[0].obs[key][3] for key in get_task("pick").proprio_keys}
    obs[rk.DEPTH] = np.repeat(episodes[0].obs[rk.DEPTH][3], 3, axis=0)  # [3, 32, 32]
    obs[rk.GRIP_STATE] = np.array([1.0], np.float32)  # the gripper closes at evaluation
    _, proprio = load_bc_policy(floored).preprocess(obs)
    assert proprio is not None and proprio[0, 0].item() == pytest.approx(0.75)  # (x − μ) / 1
    _, proprio = load_bc_policy(original).preprocess(obs)
    assert proprio is not None and proprio[0, 0].item() > 1e7  # (x − μ) / (0 + 1e-8), the original


def test_stored_checkpoint_still_loads_and_acts_the_same() -> None:
    policy = load_bc_checkpoint(ARTIFACT / "policy", task="pick", image_size=ARTIFACT_SIZE)
    inputs = dict(np.load(ARTIFACT / "inputs.npz"))
    expected = np.load(ARTIFACT / "outputs.npz")
    out = policy.base_outputs(inputs)
    for name in ("base_action", "env_action", "features", "proprio"):
        np.testing.assert_allclose(getattr(out, name).numpy(), expected[name], rtol=1e-5, atol=1e-5)
    assert np.array_equal(out.base_action[:, 0].numpy(), expected["base_action"][:, 0])  # the grip ±2
    assert policy.metadata["bc_format"] == 1 and policy.observation.image_size == ARTIFACT_SIZE


def write_artifact(folder: Path) -> None:
    """Save a small hand_vil BC policy of Pick at 48 px, with inputs and the outputs it must produce."""
    torch.manual_seed(0)
    spec = get_task("pick")
    episode = make_episode("pick", 40, ARTIFACT_SIZE, seed=3)
    episode.obs[rk.GRIP_STATE][:] = 0.0  # σ = 0: floored to 1
    proprio = {key: episode.obs[key] for key in spec.proprio_keys}
    stats = compute_norm_stats(episode.actions, proprio, spec.gripper_index, proprio_std_floor=1e-6)
    observation = ObservationSpec(rk.DEPTH, ARTIFACT_SIZE, 3, 3, spec.proprio_keys, (1, 1, 3, 3))
    kwargs = {
        "encoder": "handvil",
        "in_channels": 3,
        "proprio_dim": 8,
        "action_dim": 4,
        "num_offsets": 4,
        "gripper_index": 0,
        "num_frames": 3,
        "image_size": observation.crop_size,
        "head": None,
    }
    network = BCNetwork(**kwargs)
    network.train()
    with torch.no_grad():  # give BatchNorm non-trivial moving statistics
        for _ in range(3):
            network(torch.rand(8, 3, observation.crop_size, observation.crop_size) * 2 - 1, torch.randn(8, 8))
    env = make_env("pick", image_size=None)
    action = ActionSpec.from_space(env.action_space, spec.gripper_index)
    env.close()
    folder.mkdir(parents=True, exist_ok=True)
    save_bc_checkpoint(
        folder / "policy",
        network,
        task="pick",
        network_kwargs=kwargs,
        observation=observation,
        action=action,
        stats=stats,
        env={"image_size": ARTIFACT_SIZE, "frame_stack": 3},
        extra={"epoch": 0},
    )
    rng = np.random.default_rng(1)
    inputs = {rk.DEPTH: rng.integers(0, 256, (4, 3, ARTIFACT_SIZE, ARTIFACT_SIZE)).astype(np.uint8)}
    for key, dim in zip(spec.proprio_keys, observation.proprio_dims, strict=True):
        inputs[key] = rng.normal(size=(4, dim)).astype(np.float32)
    np.savez(folder / "inputs.npz", **inputs)
    out = load_bc_checkpoint(folder / "policy").base_outputs(inputs)
    np.savez(folder / "outputs.npz", **{name: getattr(out, name).numpy() for name in out._fields})


if __name__ == "__main__":
    write_artifact(ARTIFACT)
    print(f"wrote {ARTIFACT}")
