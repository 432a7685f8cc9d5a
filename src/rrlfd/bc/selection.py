"""Which checkpoints a BC run keeps: ``last`` after every epoch, and ``best`` by its rank (``rank``).

An epoch ranks by its validation loss, the original's rule (its ``ckpt``), or with ``select_by success`` first
by the success of rollouts of its ``last`` checkpoint on reset seeds apart from the held-out states
(``Rollouts``), then by the validation loss.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from typing import Any

from rrlfd.bc.config import BCConfig
from rrlfd.bc.network import BCNetwork
from rrlfd.bc.policy import load_bc_policy, save_bc_checkpoint
from rrlfd.eval.protocol import EvalConfig, evaluate_policy
from rrlfd.runs import RunDir

BEST = "best"
LAST = "last"


@dataclass(frozen=True)
class Checkpointer:
    """Writes ``checkpoints/NAME`` of a run: the network and everything ``load_bc_policy`` needs with it."""

    run: RunDir
    cfg: BCConfig
    data_facts: dict[str, Any]
    """The dataset's path, creation time and episode count."""
    policy: dict[str, Any]
    """``save_bc_checkpoint``'s description of the policy: ``task``, ``network_kwargs``, ``observation``,
    ``action``, ``stats`` and ``env``."""

    def save(self, network: BCNetwork, epoch: int, name: str, val_loss: float | None) -> None:
        """Write ``checkpoints/NAME`` from ``network`` after ``epoch`` epochs, with its validation loss."""
        extra = {"config": self.cfg.to_dict(), "epoch": epoch, "val_loss": val_loss, "data": self.data_facts}
        save_bc_checkpoint(self.run.checkpoint(name), network, **self.policy, extra=extra)


@dataclass(frozen=True)
class Rollouts:
    """Scores a run's ``last`` checkpoint by its success in the ``select_by success`` rollouts."""

    run: RunDir
    task: str
    env_kwargs: dict[str, Any]
    cfg: EvalConfig

    def success(self) -> float:
        """The fraction of the rollouts the ``last`` checkpoint succeeds in (the BC policy, batched envs)."""
        factory = functools.partial(load_bc_policy, self.run.path, checkpoint=LAST)
        return evaluate_policy(self.task, self.env_kwargs, factory, self.cfg).success_rate


def make_rollouts(cfg: BCConfig, run: RunDir, task: str, env_kwargs: dict[str, Any]) -> Rollouts | None:
    """The rollouts that score each epoch with ``select_by success``, else ``None``."""
    if cfg.select_by != "success":
        return None
    evaluation = EvalConfig(episodes=cfg.select_episodes, seed=cfg.select_seed, workers=1)
    return Rollouts(run, task, env_kwargs, evaluation)


def rank(val_loss: float | None, success: float | None) -> tuple[float, float]:
    """An epoch's rank for ``best``, higher is better: its rollouts' success, then its validation loss."""
    return (-1.0 if success is None else success, float("-inf") if val_loss is None else -val_loss)
