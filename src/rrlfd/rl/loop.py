"""Acting and learning for one state-based env: an actor, and ``train_dmpo`` wiring it to a learner.

Shapes: F observation features, D action dims.

The actor and the learner meet only through transitions (the actor's adder writes them into a sink) and policy
weights (``learner.policy_state()`` → ``actor.update_weights``), so actors can later run in other processes
with a remote replay and the learner on a GPU. The agent acts in normalized units: its actions live in
[-1, 1]^D (where MO-MPO's action penalty keeps them), and ``ActionScaler`` maps them to the env's bounds.
"""

from __future__ import annotations

import copy
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import gymnasium as gym
import numpy as np
import torch

from rrlfd import keys as rk
from rrlfd.envs.rollout import EpisodeResult, run_episode
from rrlfd.errors import ConfigError
from rrlfd.rl.adders import NStepTransitionAdder
from rrlfd.rl.dmpo.learner import DMPOLearner
from rrlfd.rl.encoders import ObservationNet
from rrlfd.rl.learners import LearnerConfig, sample_actions
from rrlfd.rl.learning import ACTOR_SEED_OFFSET, LearningStack
from rrlfd.rl.replay import ReplayBuffer
from rrlfd.rl.td3.learner import TD3Learner
from rrlfd.utils import check_shape

LogFn = Callable[[int, dict[str, float]], None]


class DMPOActor:
    """Sample actions from (a copy of) the DMPO policy and feed the transitions to an adder.

    Args:
        policy: a policy network; the actor keeps its own CPU copy (refreshed by ``update_weights``).
        adder: receives the steps (None for an evaluation-only actor).
        seed: seed of the actor's sampling generator.
    """

    def __init__(
        self, policy: torch.nn.Module, adder: NStepTransitionAdder | None = None, seed: int = 0
    ) -> None:
        self.policy = copy.deepcopy(policy).cpu().requires_grad_(False)
        self.adder = adder
        self.generator = torch.Generator().manual_seed(seed)

    @torch.no_grad()
    def select_action(self, obs: np.ndarray, deterministic: bool = False) -> np.ndarray:
        """Return an action for one observation.

        Args:
            obs: [F] flat observation.
            deterministic: return the policy mean instead of a sample (evaluation).

        Returns:
            [D] float32 action in the agent's (normalized, unclipped) units.
        """
        check_shape(obs, (self.policy.obs_dim,), "actor observation")
        obs_batch = torch.as_tensor(obs, dtype=torch.float32)[None]  # [1, F]
        if deterministic:
            return self.policy(obs_batch)[0][0].numpy()
        return sample_actions(self.policy, obs_batch, self.generator)[0].numpy()

    def observe_first(self, obs: np.ndarray) -> None:
        """Start an episode at ``obs`` [F]."""
        if self.adder is not None:
            self.adder.add_first(obs)

    def observe(
        self, action: np.ndarray, reward: float, next_obs: np.ndarray, terminated: bool, truncated: bool
    ) -> None:
        """Record one env step (``action`` [D] as returned by ``select_action``, ``next_obs`` [F])."""
        if self.adder is not None:
            self.adder.add(action, reward, next_obs, terminated, truncated)

    def update_weights(self, state: dict[str, torch.Tensor]) -> None:
        """Load policy weights (e.g. ``DMPOLearner.policy_state()``)."""
        self.policy.load_state_dict(state)


@dataclass(frozen=True)
class ActionScaler:
    """Map agent actions in [-1, 1]^D affinely onto the env's box [low, high] (clipping first).

    Args:
        low: [D] lower bounds of the env's action space.
        high: [D] upper bounds.
    """

    low: np.ndarray
    high: np.ndarray

    @classmethod
    def from_space(cls, space: gym.Space[Any]) -> ActionScaler:
        """Build the scaler of a flat, bounded ``Box`` action space.

        Raises:
            ConfigError: if the space is not a bounded 1-D ``Box``.
        """
        if not isinstance(space, gym.spaces.Box) or len(space.shape) != 1:
            raise ConfigError(f"DMPO needs a flat Box action space, got {space}; wrap the env to flatten it.")
        if not (np.isfinite(space.low).all() and np.isfinite(space.high).all()):
            raise ConfigError(f"DMPO needs finite action bounds, got {space}; wrap the env to bound them.")
        return cls(space.low.astype(np.float32), space.high.astype(np.float32))

    def to_env(self, action: np.ndarray) -> np.ndarray:
        """[D] agent action → [D] env action."""
        unit = (np.clip(action, -1.0, 1.0) + 1.0) / 2.0
        return (self.low + unit * (self.high - self.low)).astype(np.float32)


@dataclass
class _GreedyPolicy:
    """The actor's mean action in env units, as an ``rrlfd.envs.rollout.Policy``."""

    actor: DMPOActor
    scaler: ActionScaler

    def reset(self, env: gym.Env) -> None:
        del env

    def act(self, obs: Any) -> np.ndarray:
        return self.scaler.to_env(self.actor.select_action(_flat(obs), deterministic=True))


def _flat(obs: Any) -> np.ndarray:
    return np.asarray(obs, np.float32).reshape(-1)


def _obs_dim(space: gym.Space[Any]) -> int:
    if not isinstance(space, gym.spaces.Box) or len(space.shape) != 1:
        raise ConfigError(
            f"DMPO's state-based loop needs a flat Box observation space, got {space}; wrap the env with "
            "`gymnasium.wrappers.FlattenObservation`."
        )
    return int(space.shape[0])


def run_greedy_episodes(env: gym.Env, actor: DMPOActor, seeds: Sequence[int]) -> list[EpisodeResult]:
    """Run one episode per seed with the actor's mean action.

    Args:
        env: a flat-observation env with a bounded Box action space.
        actor: the actor (its adder is not used).
        seeds: reset seeds, one episode each.

    Returns:
        The episodes' results (``success`` from ``info["success"]`` at the last step).
    """
    policy = _GreedyPolicy(actor, ActionScaler.from_space(env.action_space))
    return [run_episode(env, policy, seed) for seed in seeds]


@dataclass
class TrainResult:
    """What ``train_dmpo`` produced.

    Args:
        actor: the actor, with the final policy weights.
        learner: the learner (its ``state_dict()`` resumes training).
        replay: the replay buffer.
        episode_returns: undiscounted return of each finished training episode.
        episode_successes: ``info["success"]`` at the last step of each finished training episode.
        num_learner_steps: learner updates run.
        last_metrics: the last update's metrics as floats (empty if no update ran).
    """

    actor: DMPOActor
    learner: DMPOLearner | TD3Learner
    replay: ReplayBuffer
    episode_returns: list[float] = field(default_factory=list)
    episode_successes: list[bool] = field(default_factory=list)
    num_learner_steps: int = 0
    last_metrics: dict[str, float] = field(default_factory=dict)


class _UpdateLog:
    """Counts learner steps into a ``TrainResult`` and calls ``log_fn`` every ``every`` of them."""

    def __init__(self, result: TrainResult, log_fn: LogFn | None, every: int) -> None:
        self.result, self.log_fn, self.every = result, log_fn, every
        self.last: dict[str, torch.Tensor] = {}

    def __call__(self, metrics: dict[str, torch.Tensor]) -> None:
        self.result.num_learner_steps += 1
        self.last = metrics
        if self.log_fn is not None and self.result.num_learner_steps % self.every == 0:
            self.log_fn(self.result.num_learner_steps, {k: v.item() for k, v in metrics.items()})


def train_dmpo(
    env_fn: Callable[[], gym.Env],
    cfg: LearnerConfig,
    num_steps: int,
    *,
    seed: int = 0,
    device: torch.device | str = "cpu",
    log_fn: LogFn | None = None,
    log_every: int = 100,
    observation: Callable[[], ObservationNet] | None = None,
) -> TrainResult:
    """Train DMPO (or TD3, given a ``TD3Config``) on one env with flat observations, on Acme's schedule.

    Everything is seeded from ``seed``: torch/NumPy (network init), the env (first reset, action space), the
    learner's and the actor's samplers and the replay's. The agent's actions are mapped to the env's bounds by
    ``ActionScaler``; the replay stores them unscaled (DMPO: unclipped, its critic clips them to [-1, 1]).

    Args:
        env_fn: builds the env (flat Box observations, bounded Box actions).
        cfg: the learner's settings (networks, losses, optimizers, replay and schedule).
        num_steps: env steps to run.
        seed: the seed.
        device: where the learner runs.
        log_fn: called as ``log_fn(learner_step, metrics)`` with float metrics every ``log_every`` updates.
        log_every: learner steps between calls of ``log_fn``.
        observation: builds a trainable encoder of the observation's pixel columns (``rrlfd.rl.encoders``).

    Returns:
        The actor, learner, replay and training statistics.

    Raises:
        ConfigError: if the env's spaces are not flat bounded boxes or ``num_steps`` is not positive.
    """
    if num_steps < 1:
        raise ConfigError(f"`num_steps` must be at least 1, got {num_steps}.")
    env = env_fn()
    obs_dim = _obs_dim(env.observation_space)
    scaler = ActionScaler.from_space(env.action_space)
    action_dim = scaler.low.shape[0]

    stack = LearningStack.build(
        cfg, obs_dim, action_dim, frames=num_steps, seed=seed, device=device, observation=observation
    )
    actor = DMPOActor(stack.learner.policy, stack.adder, seed=seed + ACTOR_SEED_OFFSET)
    result = TrainResult(actor=actor, learner=stack.learner, replay=stack.replay)
    update_log = _UpdateLog(result, log_fn, log_every)

    env.action_space.seed(seed)
    obs = _flat(env.reset(seed=seed)[0])
    actor.observe_first(obs)
    episode_return = 0.0
    for num_observations in range(1, num_steps + 1):
        action = actor.select_action(obs)
        next_obs, reward, terminated, truncated, info = env.step(scaler.to_env(action))
        next_obs = _flat(next_obs)
        actor.observe(action, float(reward), next_obs, terminated, truncated)
        episode_return += float(reward)
        if stack.learn(num_observations, on_update=update_log):
            actor.update_weights(stack.learner.policy_state())
        if terminated or truncated:
            result.episode_returns.append(episode_return)
            result.episode_successes.append(bool(info.get(rk.INFO_SUCCESS, False)))
            episode_return = 0.0
            obs = _flat(env.reset()[0])
            actor.observe_first(obs)
        else:
            obs = next_obs
    env.close()
    result.last_metrics = {k: v.item() for k, v in update_log.last.items()}
    return result
