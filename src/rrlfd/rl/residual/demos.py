"""Demonstrations as residual transitions, for RLPD-style demo mixing (Ball et al. 2023).

Shapes: T steps of an episode, D action dims, O residual observation dims.

Each demo episode of an HDF5 dataset (``rrlfd.data.hdf5``) is replayed in a training env: the env is reset
with the episode's seed (UR5 resets and ``rrlfd collect`` episodes are pure functions of it; ingested Adroit
demos need an ``initial_state_dict`` attribute) and stepped with the recorded env actions. At each step the
base sees what the residual actor's base would see, and the demo's action becomes the residual that turns the
base's env action into it, in the agent's units:

    r = clip((a_demo − b_env) / scale, critic bounds)        (``ResidualActionMap.scale``, ``critic_bounds``)

so that ``ResidualActionMap.compose(b_env, r)`` gives back the demo action wherever r is not clipped. The
reward, termination and time limit are the env's, and the steps feed an ``NStepTransitionAdder`` exactly as
the actor's do. The replay stops where the demo or the env ends, whichever comes first: a termination is a
termination; a time-limit end follows ``bootstrap_time_limit`` as in ``ResidualActor``; a demo whose actions
run out while the env goes on (UR5 demos are recorded past their success, ``end_on_success=False``) ends as a
truncation, bootstrapping from its last observation, since the env would have gone on.
"""

from __future__ import annotations

import json
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from rrlfd import keys as rk
from rrlfd.base_policy import BasePolicy
from rrlfd.data.hdf5 import INITIAL_STATE_ATTR, EpisodeData, open_dataset
from rrlfd.envs import TaskSpec, get_task, make_env
from rrlfd.envs.vector import stack_observations
from rrlfd.errors import ConfigError, DataError
from rrlfd.rl.adders import NStepTransitionAdder, TransitionBuffer
from rrlfd.rl.replay import ReplayBuffer
from rrlfd.rl.residual.actor import BaseBatch
from rrlfd.rl.residual.agent import ResidualActionMap, residual_observation

_COLLECT_SOURCE = "collect"
"""The ``source`` attribute of episodes recorded by ``rrlfd collect`` (``EpisodeRecorder.record``)."""


@dataclass(frozen=True)
class DemoReplay:
    """The demo transitions and how faithfully the env reproduced the demos.

    Args:
        buffer: the n-step transitions of every replayed step, episode after episode, in step order.
        episodes: demo episodes replayed.
        steps: env steps taken (fewer than the demos' steps where the env ended an episode first).
        successes: replays that ended in success (``info["success"]`` at their last step).
        mismatched: indices of the episodes whose replay's success differs from their stored ``success``.
    """

    buffer: ReplayBuffer
    episodes: int
    steps: int
    successes: int
    mismatched: tuple[int, ...]

    def to_dict(self) -> dict[str, Any]:
        """The figures as a JSON-able dict (``demo_*`` keys, for a command's JSON line)."""
        return {
            "demo_episodes": self.episodes,
            "demo_steps": self.steps,
            "demo_successes": self.successes,
            "demo_mismatched": len(self.mismatched),
        }


def demo_transitions(
    task: str,
    env_kwargs: Mapping[str, Any],
    demos_path: Path | str,
    make_base: Callable[[], BasePolicy],
    action_map: ResidualActionMap,
    n_step: int,
    discount: float,
    max_episodes: int | None = None,
    *,
    bootstrap_time_limit: bool = True,
    seed: int = 0,
    progress: bool = False,
) -> DemoReplay:
    """Replay the demos of ``demos_path`` through the base into a replay buffer of residual transitions.

    Args:
        task: the task; the dataset must hold demos of it.
        env_kwargs: ``make_env`` keyword arguments of the training envs (the actor's, frame stack included).
        demos_path: the HDF5 dataset (``rrlfd collect`` or ``rrlfd ingest``).
        make_base: builds the base as the residual sees it (``residual_base``); reset at every episode.
        action_map: residual ↔ env action, as the actor's.
        n_step: the adder's n.
        discount: the adder's γ.
        max_episodes: replay only the first this many episodes (``None``: all).
        bootstrap_time_limit: a time-limit end is a truncation; False: a termination (``ResidualConfig``).
        seed: seed of the returned buffer's sampler.
        progress: show a tqdm progress bar on stderr.

    Returns:
        The buffer (sized to its transitions, one per step replayed) and the replay's figures.

    Raises:
        MissingFileError: there is no file at ``demos_path``.
        DataError: the file is not a dataset of ``task``, holds no episodes, or holds Adroit demos whose
            initial state cannot be restored.
        ConfigError: ``max_episodes`` is not a positive integer.
    """
    from tqdm import tqdm

    spec = get_task(task)
    if max_episodes is not None and (isinstance(max_episodes, bool) or max_episodes < 1):
        raise ConfigError(f"`max_episodes` must be a positive integer or None; got {max_episodes!r}.")
    sink = TransitionBuffer()
    steps, successes, mismatched = 0, 0, []
    with open_dataset(demos_path, task=spec.name) as reader:
        count = len(reader) if max_episodes is None else min(len(reader), max_episodes)
        if count == 0:
            raise DataError(
                f"{reader.path} holds no episodes; collect demos with `rrlfd collect --task {task}`."
            )
        options = [_reset_options(spec, reader.episode_attrs(i), reader.path, i) for i in range(count)]
        env = make_env(spec.name, **dict(env_kwargs))
        replay = _DemoEpisode(env, BaseBatch(make_base, 1), action_map, bootstrap_time_limit)
        try:
            for i in tqdm(range(count), desc="demos", unit="episode", disable=not progress):
                episode = reader.episode(i, obs_keys=())  # actions and attributes only, no frames
                adder = NStepTransitionAdder(sink, n_step, discount)
                length, success = replay.run(episode, options[i], adder)
                steps, successes = steps + length, successes + success
                if success != episode.success:
                    mismatched.append(i)
        finally:
            env.close()
    return DemoReplay(_to_buffer(sink, seed), count, steps, successes, tuple(mismatched))


def _reset_options(spec: TaskSpec, attrs: Mapping[str, Any], path: Path, index: int) -> dict[str, Any] | None:
    """The ``reset`` options that restore the initial state of episode ``index`` (``None``: the seed does).

    Raises:
        DataError: an Adroit demo that was not recorded from its seed and has no initial state attribute.
    """
    if spec.suite == "ur5":
        return None
    if INITIAL_STATE_ATTR in attrs:
        state = json.loads(attrs[INITIAL_STATE_ATTR])
        return {"initial_state_dict": {key: np.asarray(value) for key, value in state.items()}}
    if attrs.get("source") == _COLLECT_SOURCE:
        return None
    raise DataError(
        f"{path}: episode {index} ({attrs.get('source', 'unknown source')}) is an Adroit demo without an "
        f"`{INITIAL_STATE_ATTR}` attribute, so its initial state cannot be restored from its seed; use demos "
        f"recorded with `rrlfd collect --task {spec.name}`."
    )


class _DemoEpisode:
    """Replays demo episodes in ``env`` through the base into n-step adders (see the module docstring)."""

    def __init__(
        self, env: gym.Env, bases: BaseBatch, action_map: ResidualActionMap, bootstrap_time_limit: bool
    ) -> None:
        self.env, self.bases, self.action_map = env, bases, action_map
        self.bootstrap_time_limit = bootstrap_time_limit
        self.low, self.high = action_map.critic_bounds()  # [D], [D] in residual units

    def _observe(self, obs: Mapping[str, Any]) -> tuple[np.ndarray, np.ndarray]:
        """([O] residual observation, [D] base env action) of one env observation."""
        out = self.bases.outputs(stack_observations([obs]), [0])
        return residual_observation(out)[0].numpy(), out.env_action[0].numpy()

    def residual(self, demo_action: np.ndarray, base_env_action: np.ndarray) -> np.ndarray:
        """[D] the residual (agent units, clipped to the critic's bounds) from the base to the demo action."""
        residual = (np.asarray(demo_action, np.float32) - base_env_action) / self.action_map.scale
        return np.clip(residual, self.low, self.high).astype(np.float32)

    def run(
        self, episode: EpisodeData, options: dict[str, Any] | None, adder: NStepTransitionAdder
    ) -> tuple[int, bool]:
        """Replay ``episode`` into ``adder``; returns (steps taken, ``info["success"]`` at the last one)."""
        obs, _ = self.env.reset(seed=episode.seed, options=options)
        self.bases.reset(0, self.env)
        residual_obs, base_env_action = self._observe(obs)
        adder.add_first(residual_obs)
        for t, demo_action in enumerate(episode.actions):
            residual = self.residual(demo_action, base_env_action)
            obs, reward, terminated, truncated, info = self.env.step(demo_action)
            residual_obs, base_env_action = self._observe(obs)
            success = bool(info.get(rk.INFO_SUCCESS, False))
            ends_task = terminated or (truncated and not self.bootstrap_time_limit)
            cut = not ends_task and (truncated or t == episode.length - 1)
            adder.add(residual, float(reward), residual_obs, ends_task, cut)
            if ends_task or cut:
                return t + 1, success
        raise AssertionError("unreachable: every dataset episode has at least one step")


def _to_buffer(sink: TransitionBuffer, seed: int) -> ReplayBuffer:
    """A replay buffer holding exactly the transitions ``sink`` kept, in order."""
    batch = sink.drain()
    assert batch is not None  # every replayed episode emits at least one transition
    count, obs_dim = batch["o_tm1"].shape
    buffer = ReplayBuffer(obs_dim, batch["a_tm1"].shape[1], capacity=count, seed=seed)
    buffer.add_batch(batch)
    return buffer
