"""The residual agent: its observation, how a residual is added to the base action, acting and evaluation.

Shapes: B batch, D action dims, F base features, P proprioception dims, O = D + F + P residual observation.

docs/original.md §5.2–5.3 and pitfalls 16–18, 23:

- The residual observation is [base_action (normalized), features, proprioception (normalized)]: the
  original's dm-tree sorted-key concatenation of ``{base_action, feats, visible_state}``. With
  ``visible_state="full"`` the base's ``proprio`` also holds the object positions, and with
  ``base_features=False`` its features are empty (F = 0; ``visible_state.py``).
- The residual lives in "centered" units: its continuous components are multiplied by the demos' action σ (no
  mean shift), its gripper component is raw and continuous, added to the base's ±2 command. The env action is
  ``a = b_env + [r_grip, c·σ·r_cont]`` (c = ``residual_scale``, 1 in the paper), clipped by the env.
- The replay stores the raw sampled residual (unclipped), not the env action; the critic clips it to the
  residual's bounds ``±(high − low)`` in residual units.
- Evaluation is deterministic: base action plus the residual policy's mean.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import gymnasium as gym
import numpy as np
import torch
from torch import Tensor

from rrlfd import keys as rk
from rrlfd.base_policy import BaseOutput, BasePolicy
from rrlfd.rl.dmpo.networks import GaussianPolicy
from rrlfd.rl.replay import NStepTransitionAdder
from rrlfd.utils import check_shape


def residual_observation(base: BaseOutput) -> Tensor:
    """[B, O] = concat([base action [B, D], features [B, F], proprio [B, P]]), the sorted-key order."""
    return torch.cat([base.base_action, base.features, base.proprio], dim=-1)


@dataclass(frozen=True)
class ResidualActionMap:
    """Turns residuals (in the agent's units) into env-unit corrections, and gives the critic's bounds.

    Args:
        action_std: [D] σ of the demo actions (1 in the gripper column).
        gripper_index: the gripper's column, or ``None``.
        residual_scale: c, the factor on the continuous part of the residual.
        low: [D] lower bounds of the env action space.
        high: [D] upper bounds.
    """

    action_std: np.ndarray
    gripper_index: int | None
    residual_scale: float
    low: np.ndarray
    high: np.ndarray

    @property
    def scale(self) -> np.ndarray:
        """[D] env units per residual unit: c·σ for continuous components, 1 for the raw gripper."""
        scale = self.residual_scale * np.asarray(self.action_std, np.float64)
        if self.gripper_index is not None:
            scale[self.gripper_index] = 1.0
        return scale.astype(np.float32)

    def to_env(self, residual: np.ndarray) -> np.ndarray:
        """[D] residual → [D] correction in env units (added to the base's env action)."""
        return (np.asarray(residual, np.float32) * self.scale).astype(np.float32)

    def compose(self, base_env_action: np.ndarray, residual: np.ndarray) -> np.ndarray:
        """[D] base env action + residual → [D] env action, clipped to the action space."""
        action = np.asarray(base_env_action, np.float32) + self.to_env(residual)
        return np.clip(action, self.low, self.high).astype(np.float32)

    def critic_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """([D], [D]) residual bounds that cancel any base action: ±(high − low) in residual units."""
        span = (np.asarray(self.high, np.float64) - np.asarray(self.low, np.float64)) / self.scale
        return (-span).astype(np.float32), span.astype(np.float32)


def _batch_of_one(obs: Mapping[str, Any]) -> dict[str, np.ndarray]:
    return {k: np.asarray(v)[None] for k, v in obs.items()}


@dataclass
class StepResult:
    """What one acting step produced.

    Args:
        reward: the env reward.
        terminated: the episode ended by termination.
        truncated: the episode ended by the time limit.
        info: the env info.
        episode_done: either of the two.
        residual: [D] the raw residual sample.
    """

    reward: float
    terminated: bool
    truncated: bool
    info: dict[str, Any]
    residual: np.ndarray

    @property
    def episode_done(self) -> bool:
        """Whether the episode ended."""
        return self.terminated or self.truncated


@dataclass
class EpisodeStats:
    """Running statistics of the actor's current episode."""

    seed: int = 0
    length: int = 0
    total_reward: float = 0.0
    success: bool = False
    residual_abs: list[float] = field(default_factory=list)


class ResidualActor:
    """Acts in one env with the frozen base plus a sampled residual, and feeds n-step transitions to an adder.

    It owns its env, base and a CPU copy of the residual policy; the learner reaches it only through
    ``update_weights`` and the adder's sink, so actors can run in other processes or machines.

    Args:
        env: the training env (with frame stacking as the base needs).
        base: the frozen base policy.
        policy: the residual policy network (copied).
        action_map: residual → env action.
        adder: receives the transitions (``None``: act without recording).
        seed: seed of the residual sampling generator.
        episode_seed: seed of the first training episode; episode i uses ``episode_seed + i``.
        bootstrap_time_limit: record a time-limit end as a truncation (bootstrap from the last observation);
            False: as a termination (value 0 after it).
    """

    def __init__(
        self,
        env: gym.Env,
        base: BasePolicy,
        policy: GaussianPolicy,
        action_map: ResidualActionMap,
        adder: NStepTransitionAdder | None,
        seed: int,
        episode_seed: int,
        bootstrap_time_limit: bool = True,
    ) -> None:
        import copy

        self.env, self.base, self.action_map, self.adder = env, base, action_map, adder
        self.bootstrap_time_limit = bootstrap_time_limit
        self.policy = copy.deepcopy(policy).cpu().requires_grad_(False).eval()
        self.generator = torch.Generator().manual_seed(seed)
        self.next_episode_seed = episode_seed
        self.episode = EpisodeStats()
        self._obs: dict[str, np.ndarray] | None = None
        self._base_out: BaseOutput | None = None
        self._residual_obs: np.ndarray | None = None

    def update_weights(self, state: dict[str, Tensor]) -> None:
        """Load residual policy weights (``DMPOLearner.policy_state()``)."""
        self.policy.load_state_dict(state)

    def _observe(self, obs: dict[str, np.ndarray]) -> np.ndarray:
        self._obs = obs
        self._base_out = self.base.base_outputs(_batch_of_one(obs))
        self._residual_obs = residual_observation(self._base_out)[0].numpy()
        return self._residual_obs

    def start_episode(self) -> None:
        """Reset the env with the next training seed."""
        seed = self.next_episode_seed
        self.next_episode_seed += 1
        obs, _ = self.env.reset(seed=seed)
        self.base.reset(self.env)
        residual_obs = self._observe(obs)
        if self.adder is not None:
            self.adder.add_first(residual_obs)
        self.episode = EpisodeStats(seed=seed)

    @torch.no_grad()
    def sample_residual(self, residual_obs: np.ndarray) -> np.ndarray:
        """[O] residual observation → [D] residual sampled from the policy."""
        mean, std = self.policy(torch.as_tensor(residual_obs)[None])  # [1, D] each
        noise = torch.randn(mean.shape, generator=self.generator)
        return (mean + std * noise)[0].numpy()

    def step(self) -> StepResult:
        """Take one env step (starting an episode first if none is running)."""
        if self._residual_obs is None:
            self.start_episode()
        assert self._residual_obs is not None and self._base_out is not None
        residual = self.sample_residual(self._residual_obs)
        action = self.action_map.compose(self._base_out.env_action[0].numpy(), residual)
        obs, reward, terminated, truncated, info = self.env.step(action)
        next_residual_obs = self._observe(obs)
        if self.adder is not None:
            ends_task = terminated or (truncated and not self.bootstrap_time_limit)
            self.adder.add(residual, float(reward), next_residual_obs, ends_task, truncated and not ends_task)
        ep = self.episode
        ep.length += 1
        ep.total_reward += float(reward)
        ep.success = bool(info.get(rk.INFO_SUCCESS, False))
        ep.residual_abs.append(float(np.abs(self.action_map.to_env(residual)).mean()))
        result = StepResult(float(reward), bool(terminated), bool(truncated), dict(info), residual)
        if result.episode_done:
            self._residual_obs = None
        return result


class ResidualPolicy:
    """The deterministic residual agent (base + mean residual) as an ``rrlfd.envs.Policy`` for evaluation.

    Args:
        base: the frozen base.
        policy: the residual policy network.
        action_map: residual → env action.
    """

    def __init__(self, base: BasePolicy, policy: GaussianPolicy, action_map: ResidualActionMap) -> None:
        self.base, self.action_map = base, action_map
        self.policy = policy.cpu().requires_grad_(False).eval()

    def reset(self, env: gym.Env) -> None:
        """Start an episode."""
        self.base.reset(env)

    @torch.no_grad()
    def act(self, obs: Mapping[str, Any]) -> np.ndarray:
        """Return the env action: base action plus the residual policy's mean."""
        base_out = self.base.base_outputs(_batch_of_one(obs))
        residual_obs = residual_observation(base_out)
        check_shape(residual_obs, (1, self.policy.obs_dim), "residual observation")
        mean, _ = self.policy(residual_obs)
        return self.action_map.compose(base_out.env_action[0].numpy(), mean[0].numpy())
