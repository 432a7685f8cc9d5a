"""The learner side every method shares: a learner (DMPO or TD3), n-step replay and Acme's update schedule.

Shapes: F observation features, D action dims.

``LearningStack.build`` wires the pieces the same way for the state-based loop (``rrlfd.rl.loop``) and for
the residual trainer, so a new method (fine-tuning, RL from scratch) gets them with one call. Actors meet the
stack only through its adder (transitions in) and ``learner.policy_state()`` (weights out).
"""

from __future__ import annotations

import os
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
import torch

from rrlfd.errors import ConfigError
from rrlfd.rl.adders import NStepTransitionAdder
from rrlfd.rl.dmpo.learner import DMPOLearner
from rrlfd.rl.encoders import ObservationNet
from rrlfd.rl.learners import LearnerConfig, build_learner
from rrlfd.rl.replay import MixedReplay, ReplayBuffer, replay_nbytes
from rrlfd.rl.schedule import UpdateSchedule
from rrlfd.rl.td3.learner import TD3Learner
from rrlfd.utils import seed_everything

ACTOR_SEED_OFFSET = 1
"""The actor's sampler is seeded with ``seed + 1``."""
_REPLAY_SEED_OFFSET = 2

UpdateHook = Callable[[dict[str, torch.Tensor]], None]


def check_replay_fits(size: int, capacity: int) -> None:
    """Refuse a replay bigger than the machine's memory before allocating it.

    NumPy allocates the pages as transitions arrive, so such a replay would only fail hours into the run.

    Raises:
        ConfigError: the full replay would not fit.
    """
    total = os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
    if size > total:
        raise ConfigError(
            f"the replay needs {size / 2**30:.1f} GiB when full ({capacity} transitions) and this machine "
            f"has {total / 2**30:.1f} GiB; lower `--frames` or the learner's `max_replay_size`."
        )


@dataclass
class MetricsMean:
    """Running sums of learner metrics (tensors, so nothing syncs until ``mean`` is read)."""

    sums: dict[str, torch.Tensor] = field(default_factory=dict)
    count: int = 0

    def add(self, metrics: dict[str, torch.Tensor]) -> None:
        """Add one update's metrics."""
        for key, value in metrics.items():
            self.sums[key] = self.sums[key] + value if key in self.sums else value.clone()
        self.count += 1

    def mean(self) -> dict[str, float]:
        """The mean of each metric since the last ``reset`` (empty if no update ran)."""
        return {key: (value / self.count).item() for key, value in self.sums.items()}

    def reset(self) -> None:
        """Start a new interval."""
        self.sums, self.count = {}, 0


@dataclass
class LearningStack:
    """A learner with its replay, n-step adder and update schedule.

    Args:
        cfg: the learner's settings (``DMPOConfig`` or ``TD3Config``).
        learner: the learner (networks, targets, optimizers).
        replay: the replay buffer the adder writes into.
        adder: turns actor steps into n-step transitions.
        schedule: how many learner steps each new observation allows.
    """

    cfg: LearnerConfig
    learner: DMPOLearner | TD3Learner
    replay: ReplayBuffer | MixedReplay
    adder: NStepTransitionAdder
    schedule: UpdateSchedule
    metrics: MetricsMean = field(default_factory=MetricsMean)

    @classmethod
    def build(
        cls,
        cfg: LearnerConfig,
        obs_dim: int,
        action_dim: int,
        *,
        frames: int,
        seed: int,
        device: torch.device | str = "cpu",
        action_low: float | np.ndarray = -1.0,
        action_high: float | np.ndarray = 1.0,
        observation: Callable[[], ObservationNet] | None = None,
    ) -> LearningStack:
        """Seed everything from ``seed`` and build the stack for ``frames`` env steps.

        Args:
            cfg: the learner's settings; their type picks the learner.
            obs_dim: F.
            action_dim: D.
            frames: env steps the run will take (the replay holds at most that many).
            seed: seeds torch/NumPy (network init), the learner's sampler and the replay (``seed + 2``).
            device: where the learner runs.
            action_low: [D] (or a scalar) lower bounds of the actions DMPO's critic sees.
            action_high: [D] upper bounds.
            observation: builds the trainable encoder of the pixel columns, after the seeding (None: flat
                features); the replay then keeps those columns as uint8.
        """
        seed_everything(seed)
        encoder = None if observation is None else observation()
        learner = build_learner(
            cfg, obs_dim, action_dim, device=device, seed=seed, action_low=action_low,
            action_high=action_high, observation=encoder,
        )  # fmt: skip
        capacity = min(cfg.max_replay_size, frames)
        pixels = None if encoder is None else encoder.layout.columns
        check_replay_fits(replay_nbytes(obs_dim, action_dim, capacity, pixels), capacity)
        replay = ReplayBuffer(
            obs_dim, action_dim, capacity=capacity, seed=seed + _REPLAY_SEED_OFFSET, pixel_slice=pixels
        )
        adder = NStepTransitionAdder(replay, cfg.n_step, cfg.discount)
        schedule = UpdateSchedule(cfg.min_observations, cfg.observations_per_step)
        return cls(cfg, learner, replay, adder, schedule)

    def learn(self, num_observations: int, on_update: UpdateHook | None = None) -> int:
        """Run the learner steps the schedule allows after ``num_observations`` env steps.

        Args:
            num_observations: env steps so far.
            on_update: called with each update's metrics (tensors), after they are added to ``metrics``.

        Returns:
            The number of learner steps run.
        """
        num_updates = self.schedule.num_learner_steps(num_observations)
        for _ in range(num_updates):
            update = self.learner.update(self.replay.sample(self.cfg.batch_size, self.learner.device))
            self.metrics.add(update)
            if on_update is not None:
                on_update(update)
        return num_updates
