"""The residual actor: N envs stepped together, one batched call of the base and of the residual per step.

Shapes: N envs, M of them in a call, D action dims, O residual observation dims.

Each env has its own n-step adder and episode bookkeeping; an env whose episode ends is reset at once with the
next training seed (episodes are numbered across the envs in the order they start, env index breaking ties),
so a run is a function of the seed and N. With N = 1 it is the original's one-env loop
(``rrlfd/residual/environment_loop.py``).
"""

from __future__ import annotations

import copy
import functools
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from typing import Any

import gymnasium as gym
import numpy as np
import torch
from torch import Tensor

from rrlfd import keys as rk
from rrlfd.base_policy import BaseOutput, BasePolicy, checked
from rrlfd.envs import make_env
from rrlfd.envs.vector import EnvPool, PerEnv, SpacesView, StepBatch
from rrlfd.rl.adders import NStepTransitionAdder, TransitionSink
from rrlfd.rl.learners import sample_actions
from rrlfd.rl.residual.agent import ResidualActionMap, residual_observation
from rrlfd.rl.residual.visible_state import PolicyInputs, with_residual_inputs

ACTOR_SEED_STRIDE = 1_000
"""Actor k of several (Ray) samples with seed + k·stride."""
EPISODE_SEED_STRIDE = 10_000_000
"""Actor k of several starts its training episodes at episode_seed + k·stride."""


@dataclass
class EpisodeStats:
    """Running statistics of one env's current episode."""

    seed: int = 0
    length: int = 0
    total_reward: float = 0.0
    success: bool = False
    residual_abs: list[float] = field(default_factory=list)


@dataclass(frozen=True)
class ResidualGate:
    """Which steps apply the sampled residual; the others store and apply a zero residual (the base alone).

    None in the first ``base_only_frames`` (a warm-up of base-only frames before learning, as ResFiT), then
    each step with a probability rising linearly from 0 to 1 over ``ramp_frames`` (Policy Decorator's
    progressive exploration), then every step. Both 0: every step, with no draw (the original's loop).
    """

    base_only_frames: int = 0
    ramp_frames: int = 0

    def probability(self, frames: int) -> float:
        """The chance that a step at ``frames`` frames applies the sampled residual."""
        after = frames - self.base_only_frames
        if after < 0:
            return 0.0
        return 1.0 if after >= self.ramp_frames else after / self.ramp_frames


class BaseBatch:
    """The frozen base for N envs: one instance for the batch when it is stateless, else one per env.

    Args:
        make_base: builds the base as the residual sees it.
        num_envs: N.
    """

    def __init__(self, make_base: Callable[[], BasePolicy], num_envs: int) -> None:
        self.bases = PerEnv(make_base(), make_base, num_envs)
        self.stateless = self.bases.stateless

    @property
    def first(self) -> BasePolicy:
        """The (first) instance: its ``action_std`` and ``feature_dim`` are every instance's."""
        return self.bases[0]

    def reset(self, index: int, env: gym.Env | SpacesView) -> None:
        """Start an episode of env ``index``."""
        self.bases[index].reset(env)

    def outputs(self, obs: dict[str, np.ndarray], indices: Sequence[int]) -> BaseOutput:
        """The base's outputs for the M observations ``obs`` ([M, ...] per key) of envs ``indices``."""
        if self.stateless:
            return checked(self.bases[0].base_outputs(obs), len(indices))
        rows = [
            checked(self.bases[i].base_outputs({k: v[m : m + 1] for k, v in obs.items()}), 1)
            for m, i in enumerate(indices)
        ]
        return BaseOutput(*(torch.cat(parts) for parts in zip(*rows, strict=True)))


class ResidualActor:
    """Acts in N envs with the frozen base plus sampled residuals and feeds each env's n-step adder.

    It owns its envs, base and a CPU copy of the residual policy; the learner reaches it only through
    ``update_weights`` and the adders' sink, so actors can run in other threads, processes or machines.

    Args:
        pool: the training envs (with frame stacking as the base needs).
        bases: the frozen base for the pool's envs.
        policy: the residual policy network (copied).
        action_map: residual → env action.
        adders: one per env (``None``: act without recording).
        seed: seed of the residual sampling generator.
        episode_seed: seed of the first training episode; the i-th episode started uses ``episode_seed + i``.
        bootstrap_time_limit: record a time-limit end as a truncation (bootstrap from the last observation);
            False: as a termination (value 0 after it).
        gate: which steps apply the residual, by the frames this actor has taken.
    """

    def __init__(
        self,
        pool: EnvPool,
        bases: BaseBatch,
        policy: torch.nn.Module,
        action_map: ResidualActionMap,
        adders: Sequence[NStepTransitionAdder] | None,
        seed: int,
        episode_seed: int,
        bootstrap_time_limit: bool = True,
        gate: ResidualGate = ResidualGate(),
    ) -> None:
        if adders is not None and len(adders) != pool.num_envs:
            raise ValueError(f"an actor of {pool.num_envs} envs needs as many adders; got {len(adders)}.")
        self.pool, self.bases, self.action_map, self.adders = pool, bases, action_map, adders
        self.bootstrap_time_limit, self.gate, self.frames = bootstrap_time_limit, gate, 0
        self.policy = copy.deepcopy(policy).cpu().requires_grad_(False).eval()
        self.generator = torch.Generator().manual_seed(seed)
        self.next_episode_seed = episode_seed
        self.episodes = [EpisodeStats() for _ in range(pool.num_envs)]
        self._residual_obs: np.ndarray | None = None  # [N, O]
        self._env_action: np.ndarray | None = None  # [N, D] the base's env action
        # Envs whose next episode starts at the next ``step`` (not at the end of the last one, so that a run
        # saved at an episode end resumes exactly).
        self._to_start = list(range(pool.num_envs))

    @property
    def num_envs(self) -> int:
        """N, the frames one ``step`` takes."""
        return self.pool.num_envs

    def update_weights(self, state: dict[str, Tensor]) -> None:
        """Load residual policy weights (the learner's ``policy_state()``)."""
        self.policy.load_state_dict(state)

    def close(self) -> None:
        """Close the envs."""
        self.pool.close()

    def _observe(self, obs: dict[str, np.ndarray], indices: Sequence[int]) -> tuple[np.ndarray, np.ndarray]:
        """([M, O] residual observations, [M, D] base env actions) of envs ``indices``."""
        out = self.bases.outputs(obs, indices)
        return residual_observation(out).numpy(), out.env_action.numpy()

    def start_episodes(self, indices: Sequence[int]) -> None:
        """Reset envs ``indices`` with the next training seeds and start their adders."""
        seeds = list(range(self.next_episode_seed, self.next_episode_seed + len(indices)))
        self.next_episode_seed += len(indices)
        obs = self.pool.reset(indices, seeds)
        for i in indices:
            self.bases.reset(i, self.pool.env_view(i))
        residual_obs, env_action = self._observe(obs, indices)
        if self._residual_obs is None or self._env_action is None:
            self._residual_obs = np.zeros((self.num_envs, residual_obs.shape[1]), np.float32)
            self._env_action = np.zeros((self.num_envs, env_action.shape[1]), np.float32)
        self._residual_obs[list(indices)], self._env_action[list(indices)] = residual_obs, env_action
        for m, i in enumerate(indices):
            if self.adders is not None:
                self.adders[i].add_first(residual_obs[m])
            self.episodes[i] = EpisodeStats(seed=seeds[m])

    def sample_residual(self, residual_obs: np.ndarray) -> np.ndarray:
        """[M, O] residual observations → [M, D] residuals sampled from the policy (0 where gated off)."""
        residual = sample_actions(self.policy, torch.as_tensor(residual_obs), self.generator)  # [M, D]
        p = self.gate.probability(self.frames)
        if p < 1.0:
            shut = torch.rand(residual.shape[0], generator=self.generator) >= p  # [M]
            residual[shut] = 0.0
        return residual.numpy()

    def step(self) -> list[EpisodeStats]:
        """Step every env once (starting episodes where one ended); returns the episodes that ended."""
        if self._to_start:
            self.start_episodes(self._to_start)
            self._to_start = []
        assert self._residual_obs is not None and self._env_action is not None
        every = range(self.num_envs)
        residual = self.sample_residual(self._residual_obs)
        batch = self.pool.step(every, self.action_map.compose(self._env_action, residual))
        self.frames += self.num_envs
        next_obs, next_action = self._observe(batch.obs, every)
        ended = batch.terminated | batch.truncated
        for i in every:
            self._record(i, residual[i], next_obs[i], batch)
        self._residual_obs, self._env_action = next_obs, next_action
        self._to_start = [i for i in every if ended[i]]
        return [self.episodes[i] for i in self._to_start]

    def _record(self, i: int, residual: np.ndarray, next_obs: np.ndarray, batch: StepBatch) -> None:
        """Feed env ``i``'s adder with its step (row ``i`` of ``batch``) and count it in its episode."""
        m = i
        terminated, truncated = bool(batch.terminated[m]), bool(batch.truncated[m])
        if self.adders is not None:
            ends_task = terminated or (truncated and not self.bootstrap_time_limit)
            self.adders[i].add(
                residual, float(batch.rewards[m]), next_obs, ends_task, truncated and not ends_task
            )
        ep = self.episodes[i]
        ep.length += 1
        ep.total_reward += float(batch.rewards[m])
        ep.success = bool(batch.infos[m].get(rk.INFO_SUCCESS, False))
        ep.residual_abs.append(float(np.abs(self.action_map.to_env(residual)).mean()))

    def state_dict(self) -> dict[str, Any]:
        """What resuming needs: the sampler, the next seed, the frames and each adder's running episode."""
        return {
            "generator": self.generator.get_state(),
            "next_episode_seed": self.next_episode_seed,
            "frames": self.frames,
            "adders": [a.state_dict() for a in self.adders] if self.adders is not None else None,
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restore a ``state_dict()``.

        The episodes that were running end as truncations (their envs cannot be restored), and the next
        ``step`` starts new ones.
        """
        self.generator.set_state(state["generator"])
        self.next_episode_seed = int(state["next_episode_seed"])
        self.frames = int(state.get("frames", 0))  # states before the gate did not count them
        if self.adders is not None and state.get("adders") is not None:
            for adder, adder_state in zip(self.adders, state["adders"], strict=True):
                adder.load_state_dict(adder_state)
                adder.truncate()
        self._to_start = list(range(self.num_envs))


def residual_base(base_factory: Callable[[], BasePolicy], task: str, inputs: PolicyInputs) -> BasePolicy:
    """The base as the RL policy sees it (``with_residual_inputs`` of ``base_factory()``)."""
    return with_residual_inputs(base_factory(), task, inputs)


def make_pool(
    task: str, env_kwargs: dict[str, Any], num_envs: int, env_runner: str, stateless: bool
) -> EnvPool:
    """N training envs: in worker processes under ``process``, or ``auto`` with N > 1 and a stateless base."""
    processes = env_runner == "process" or (env_runner == "auto" and num_envs > 1 and stateless)
    return EnvPool(functools.partial(make_env, task, **env_kwargs), num_envs, processes)


@dataclass(frozen=True)
class ActorSpec:
    """Everything needed to build a residual actor, here or in another process (picklable).

    Args:
        task: the task.
        env_kwargs: ``make_env`` keyword arguments of the training envs.
        base_factory: builds the frozen base (before ``residual_base``'s wrapping).
        inputs: what the policy sees (``residual.config.policy_inputs``).
        num_envs: N.
        env_runner: ``ResidualConfig.env_runner``.
        action_map: residual → env action.
        policy: the residual policy network (its weights follow with ``update_weights``).
        n_step: the adders' n.
        discount: the adders' γ.
        seed: seed of the residual sampler.
        episode_seed: seed of the first training episode.
        bootstrap_time_limit: ``ResidualConfig.bootstrap_time_limit``.
        gate: which of this actor's steps apply the residual.
    """

    task: str
    env_kwargs: dict[str, Any]
    base_factory: Callable[[], BasePolicy]
    inputs: PolicyInputs
    num_envs: int
    env_runner: str
    action_map: ResidualActionMap
    policy: torch.nn.Module
    n_step: int
    discount: float
    seed: int
    episode_seed: int
    bootstrap_time_limit: bool
    gate: ResidualGate = ResidualGate()

    def make_base(self) -> BasePolicy:
        """One base as the residual sees it."""
        return residual_base(self.base_factory, self.task, self.inputs)

    def make_pool(self, stateless: bool) -> EnvPool:
        """The N training envs."""
        return make_pool(self.task, self.env_kwargs, self.num_envs, self.env_runner, stateless)

    def for_actor(self, index: int) -> ActorSpec:
        """The spec of actor ``index`` of several: its own sampler seed and range of episode seeds."""
        return replace(
            self,
            seed=self.seed + index * ACTOR_SEED_STRIDE,
            episode_seed=self.episode_seed + index * EPISODE_SEED_STRIDE,
        )

    def build(
        self, sink: TransitionSink, bases: BaseBatch | None = None, pool: EnvPool | None = None
    ) -> ResidualActor:
        """The actor, its adders writing into ``sink`` (``bases`` and ``pool``: ones already built)."""
        bases = bases or BaseBatch(self.make_base, self.num_envs)
        pool = pool or self.make_pool(bases.stateless)
        adders = [NStepTransitionAdder(sink, self.n_step, self.discount) for _ in range(self.num_envs)]
        return ResidualActor(
            pool, bases, self.policy, self.action_map, adders, self.seed, self.episode_seed,
            bootstrap_time_limit=self.bootstrap_time_limit, gate=self.gate,
        )  # fmt: skip
