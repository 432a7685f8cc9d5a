"""Synthetic demonstrations with the key layouts of the task registry (the envs are not needed)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from rrlfd import keys as rk
from rrlfd.data import DatasetWriter, EpisodeData
from rrlfd.envs import TaskSpec, get_task

# Sizes of one step of each key (UR5 as in keys.py; Adroit door as in the hand_vil boundaries).
KEY_DIMS = {
    rk.GRIP_STATE: 1,
    rk.GRIP_VELOCITY: 1,
    rk.LINEAR_VELOCITY: 3,
    rk.TOOL_POSITION: 3,
    rk.CUBE_POSITION: 3,
    rk.BOWL_POSITION: 3,
    rk.GOAL_POSITION: 3,
    rk.QPOS: 28,
    rk.QVEL: 28,
    rk.PALM_POS: 3,
    rk.TACTILE: 41,
    rk.FULL_STATE: 39,
}
SIM_STATE_DIM = 13


def frame_shape(spec: TaskSpec, image_size: int, num_views: int) -> tuple[int, ...]:
    rgb = (3,) if spec.image_key == rk.RGB else ()
    return (num_views, image_size, image_size, *rgb)


def make_episode(
    task: str, length: int, image_size: int, num_views: int = 1, seed: int = 0, close_at: int | None = None
) -> EpisodeData:
    """A random episode; UR5 tasks command +2 (open) before ``close_at`` and -2 from then on."""
    spec = get_task(task)
    rng = np.random.default_rng(seed)
    obs = {spec.image_key: rng.integers(0, 256, size=(length, *frame_shape(spec, image_size, num_views)))}
    obs[spec.image_key] = obs[spec.image_key].astype(np.uint8)
    for key in (*spec.proprio_keys, *spec.full_state_keys):
        obs[key] = rng.normal(size=(length, KEY_DIMS[key])).astype(np.float32)
    actions = rng.normal(size=(length, spec.action_dim)).astype(np.float32)
    if spec.gripper_index is not None:
        close_at = length // 2 if close_at is None else close_at
        command = np.where(np.arange(length) < close_at, 2.0, -2.0).astype(np.float32)
        actions[:, spec.gripper_index] = command
        observed = np.concatenate([[2.0], command[:-1]]).astype(np.float32)  # lags the command by one step
        obs[rk.GRIP_VELOCITY] = observed[:, None]
    return EpisodeData(
        obs=obs,
        actions=actions,
        rewards=rng.random(length).astype(np.float32),
        sim_states=rng.normal(size=(length, SIM_STATE_DIM)),
        seed=seed,
        success=bool(seed % 2 == 0),
        attrs={
            "source": f"synthetic-{seed}",
            "success_any": True,
            "viewpoints": [{"view": v} for v in range(num_views)],
        },
    )


def write_dataset(
    path: Path, task: str, lengths: list[int], image_size: int, num_views: int = 1, **kwargs: object
) -> list[EpisodeData]:
    """Write one synthetic episode per entry of ``lengths`` (seeds 0, 1, ...) and return them."""
    episodes = [make_episode(task, t, image_size, num_views, seed=i) for i, t in enumerate(lengths)]
    with DatasetWriter(path, task, image_size, num_views=num_views, **kwargs) as writer:  # type: ignore[arg-type]
        for episode in episodes:
            writer.add_episode(episode)
    return episodes
