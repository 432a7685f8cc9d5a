"""Residual training: DMPO on the frozen base's features, evaluated by a callable it is given, resumable.

The loop (the original's ``rrlfd/residual/environment_loop.py``, docs/original.md §5.6): one actor steps the
env with base + sampled residual and feeds n-step transitions into the replay; the learner takes Acme's
scheduled steps (one per ``batch_size / samples_per_insert`` env steps after ``min_observations``) and the
actor receives the new policy weights. Evaluation (deterministic: base + mean residual) runs at frame 0,
before any learning, then every ``eval_every`` frames and at the end, through the ``evaluate`` callable the
caller passes (the shared protocol, built at the top of the package). The resumable state (learner, replay,
counters, generators) is saved at episode ends every ``checkpoint_every`` frames, so an interrupted run
continues where it left off.

The trainer knows its base only as a factory of a ``BasePolicy``: a BC run, a scripted controller or any
black box; whoever builds the trainer builds the base.
"""

from __future__ import annotations

import functools
import time
from collections import deque
from collections.abc import Callable, Mapping
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch

from rrlfd import checkpoint as ckpt
from rrlfd import runs
from rrlfd.base_policy import BasePolicy
from rrlfd.envs import Policy, get_task, make_env
from rrlfd.errors import DataError
from rrlfd.metrics import MetricsLogger
from rrlfd.rl.dmpo.config import DMPOConfig
from rrlfd.rl.learning import ACTOR_SEED_OFFSET, LearningStack
from rrlfd.rl.residual.agent import ResidualActionMap, ResidualActor, residual_observation
from rrlfd.rl.residual.checkpoint import RESIDUAL_KIND, load_residual_policy, save_residual_checkpoint
from rrlfd.rl.residual.config import ResidualConfig, describe_inputs
from rrlfd.rl.residual.visible_state import with_residual_inputs

_STATE_VERSION = 1
REPLAY_FILE = "replay.npz"
EVAL_HISTORY_FILE = "evaluations.json"
EVAL_DIR = "eval"
_RECENT_EPISODES = 20  # training success rate in the progress bar is over this many episodes

BaseFactory = Callable[[], BasePolicy]
"""A picklable callable that builds the base (in the trainer and in each evaluation worker)."""
Evaluator = Callable[[Callable[[], Policy], Path], Mapping[str, Any]]
"""``evaluate(policy_factory, out_dir)``: evaluate the policy, write its episodes under ``out_dir`` and return
its summary (``success_rate``, ``ci95``, ``mean_success_length``, ``episodes``, ``seconds``)."""


@dataclass
class _Interval:
    """What happened since the last metrics row: finished episodes and the frame rate."""

    episodes: list[tuple[float, int, bool, float]] = field(default_factory=list)
    frames: int = 0
    start: float = field(default_factory=time.perf_counter)

    def row(self) -> dict[str, float]:
        """The training-episode and speed metrics of the interval."""
        row = {"charts/sps": self.frames / max(time.perf_counter() - self.start, 1e-9)}
        if self.episodes:
            returns, lengths, successes, magnitudes = zip(*self.episodes, strict=True)
            row["train/episode_return"] = float(np.mean(returns))
            row["train/episode_length"] = float(np.mean(lengths))
            row["train/success_rate"] = float(np.mean(successes))
            row["train/residual_abs"] = float(np.mean(magnitudes))
        return row


def _every(frames: int, period: int) -> int:
    """The first multiple of ``period`` after ``frames``."""
    return (frames // period + 1) * period


class ResidualTrainer:
    """Train a residual policy on top of a frozen base (Alakuijala et al. 2021, Sec. III).

    Args:
        run_dir: the run directory (created, or resumed if it holds the same run).
        base_factory: builds the frozen base (picklable: evaluation workers call it too). The trainer adds
            or drops what ``cfg.visible_state`` and ``cfg.base_features`` say.
        task: the task name.
        env_kwargs: ``make_env`` keyword arguments the base needs (written to ``run.json``).
        cfg: residual settings.
        dmpo: DMPO settings.
        evaluate: evaluates a policy factory into a directory (see ``Evaluator``).
        base_id: how the base is named (a BC run directory, ``scripted``, ``python:module:factory``):
            recorded, and used by ``rrlfd eval`` to rebuild the base; ``None`` for a base built in Python.
        preset: the preset the settings came from (recorded in the summary).
    """

    def __init__(
        self,
        run_dir: Path,
        base_factory: BaseFactory,
        task: str,
        env_kwargs: Mapping[str, Any],
        cfg: ResidualConfig,
        dmpo: DMPOConfig,
        evaluate: Evaluator,
        *,
        base_id: str | None = None,
        preset: str | None = None,
    ) -> None:
        self.run = runs.RunDir(Path(run_dir))
        self.task, self.cfg, self.dmpo = get_task(task).name, cfg, dmpo
        self.env_kwargs, self.base_factory, self._evaluate = dict(env_kwargs), base_factory, evaluate
        self.base_id, self.preset = base_id, preset
        self.resuming = self._claim_run_dir()
        # The base as the residual sees it (object positions added under visible_state "full", the features
        # dropped under base_features=False).
        base = base_factory()
        self._feature_dim = int(base.feature_dim)
        self.base = with_residual_inputs(base, self.task, cfg.visible_state, cfg.base_features)
        self.env = make_env(self.task, **self._train_env_kwargs())
        space = self.env.action_space
        self.action_map = ResidualActionMap(
            action_std=np.asarray(torch.as_tensor(self.base.action_std).cpu(), np.float32),
            gripper_index=get_task(self.task).gripper_index,
            residual_scale=cfg.residual_scale,
            low=np.asarray(space.low, np.float32),
            high=np.asarray(space.high, np.float32),
        )
        low, high = self.action_map.critic_bounds()
        self.stack = LearningStack.build(
            dmpo, self._residual_obs_dim(), int(space.shape[0]), frames=cfg.frames, seed=cfg.seed,
            device=cfg.device, action_low=low, action_high=high,
        )  # fmt: skip
        self.learner, self.replay = self.stack.learner, self.stack.replay
        self.actor = ResidualActor(
            self.env, self.base, self.learner.policy, self.action_map, self.stack.adder,
            cfg.seed + ACTOR_SEED_OFFSET, cfg.train_seed, bootstrap_time_limit=cfg.bootstrap_time_limit,
        )  # fmt: skip
        self.frames = self.episodes = self.learner_steps = 0
        self.evaluations: list[dict[str, Any]] = []
        if self.resuming:
            self._load_state()
        self.logger = MetricsLogger(
            self.run.metrics,
            self.run.tensorboard,
            step_key="env_steps",
            resume_after=self.frames if self.resuming else None,
        )

    def _claim_run_dir(self) -> bool:
        """Check that the run directory is new or holds this run, record the run; True if it resumes."""
        identity = {
            "kind": RESIDUAL_KIND,
            "task": self.task,
            "base_run": str(self.base_id),
            "env": self.env_kwargs,
            "residual": asdict(self.cfg),
            "dmpo": asdict(self.dmpo),
        }
        # How many processes evaluate changes the wall time, not the results: resuming may change it.
        same_run = runs.check_same_run(self.run, identity, ignore=("residual.eval_workers",))
        runs.write_yaml(self.run.config, {**identity, "preset": self.preset})
        runs.write_run_info(self.run, RESIDUAL_KIND, self.task, self.env_kwargs)
        return same_run and self.run.train_state.is_file()

    def _train_env_kwargs(self) -> dict[str, Any]:
        kwargs = dict(self.env_kwargs)
        if get_task(self.task).suite == "adroit":
            kwargs["end_on_success"] = self.cfg.end_on_success
        return kwargs

    def _residual_obs_dim(self) -> int:
        obs, _ = self.env.reset(seed=self.cfg.train_seed)
        self.base.reset(self.env)
        base_out = self.base.base_outputs({k: np.asarray(v)[None] for k, v in obs.items()})
        return int(residual_observation(base_out).shape[-1])

    # ------------------------------------------------------------------------------------ state

    def _save_state(self) -> None:
        self.replay.save(self.run.path / REPLAY_FILE)
        ckpt.save_state(
            self.run.train_state,
            {
                "version": _STATE_VERSION,
                "frames": self.frames,
                "episodes": self.episodes,
                "learner_steps": self.learner_steps,
                "next_episode_seed": self.actor.next_episode_seed,
                "actor_generator": self.actor.generator.get_state(),
                "learner": self.learner.state_dict(),
                "torch_rng": torch.get_rng_state(),
                "evaluations": self.evaluations,
            },
        )
        self._save_policy("latest")

    def _load_state(self) -> None:
        state = ckpt.load_state(self.run.train_state)
        if state.get("version") != _STATE_VERSION:
            raise DataError(
                f"{self.run.train_state} has state version {state.get('version')!r}, expected "
                f"{_STATE_VERSION}; start a new run with another `--out`."
            )
        self.learner.load_state_dict(state["learner"])
        self.replay.load(self.run.path / REPLAY_FILE)
        self.frames, self.episodes = int(state["frames"]), int(state["episodes"])
        self.learner_steps = int(state["learner_steps"])
        self.actor.next_episode_seed = int(state["next_episode_seed"])
        self.actor.generator.set_state(state["actor_generator"])
        self.actor.update_weights(self.learner.policy_state())
        torch.set_rng_state(state["torch_rng"])
        self.evaluations = list(state["evaluations"])

    def _save_policy(self, name: str) -> Path:
        return save_residual_checkpoint(
            self.run.checkpoint(name),
            self.learner.policy,
            dmpo=self.dmpo,
            action_map=self.action_map,
            task=self.task,
            base_run=self.base_id,
            frames=self.frames,
            visible_state=self.cfg.visible_state,
            base_features=self.cfg.base_features,
            residual_inputs=describe_inputs(self.cfg, self._feature_dim),
        )

    # ------------------------------------------------------------------------------------ evaluation

    def evaluate_and_log(self, progress: Any = None) -> dict[str, Any]:
        """Evaluate the current policy (base + mean residual) with the given evaluator and log the result."""
        name = f"residual_{self.frames:09d}"
        self._save_policy(name)
        factory = functools.partial(
            load_residual_policy, self.run.path, checkpoint=name, base_factory=self.base_factory
        )
        if progress is not None:
            progress.set_description(f"evaluating at {self.frames} frames")
        out_dir = self.run.path / EVAL_DIR / name
        result = self._evaluate(factory, out_dir)
        record = {
            "frames": self.frames,
            "success_rate": result["success_rate"],
            "ci95": list(result["ci95"]),
            "mean_success_length": result["mean_success_length"],
            "episodes": result["episodes"],
            "seconds": round(result["seconds"], 1),
            "eval_dir": str(out_dir.relative_to(self.run.path)),
        }
        self.evaluations.append(record)
        runs.write_json(self.run.path / EVAL_HISTORY_FILE, {"evaluations": self.evaluations})
        low, high = record["ci95"]
        self.logger.write(
            self.frames,
            {
                "eval/success_rate": record["success_rate"],
                "eval/ci95_low": low,
                "eval/ci95_high": high,
                "eval/mean_success_length": record["mean_success_length"],
            },
        )
        if progress is not None:
            progress.set_description("training")
        return record

    # ------------------------------------------------------------------------------------ training

    def train(self, progress: bool = True) -> dict[str, Any]:
        """Run until ``cfg.frames`` env steps, then evaluate a last time; returns the summary."""
        from tqdm import tqdm

        start, start_frames = time.perf_counter(), self.frames
        bar = tqdm(
            total=self.cfg.frames, initial=self.frames, unit="frame", desc="training", disable=not progress
        )
        try:
            if not self.evaluations and self.frames == 0 and self.cfg.eval_at_start:
                self.evaluate_and_log(bar)
            self._run_frames(bar)
        finally:
            bar.close()
        self._finish()
        summary = self.summary()
        summary["seconds_this_call"] = round(time.perf_counter() - start, 1)
        summary["frames_this_call"] = self.frames - start_frames
        return summary

    def _run_frames(self, bar: Any) -> None:
        """Act, learn, log, evaluate and checkpoint on schedule until the frame budget is spent."""
        cfg = self.cfg
        next_eval, next_log = _every(self.frames, cfg.eval_every), _every(self.frames, cfg.log_every)
        next_checkpoint = _every(self.frames, cfg.checkpoint_every)
        recent: deque[bool] = deque(maxlen=_RECENT_EPISODES)
        interval = _Interval()
        while self.frames < cfg.frames:
            done = self._act_and_learn()
            interval.frames += 1
            bar.update(1)
            if done:
                ep = self.actor.episode
                recent.append(ep.success)
                interval.episodes.append(
                    (ep.total_reward, ep.length, ep.success, float(np.mean(ep.residual_abs)))
                )
                bar.set_postfix(episodes=self.episodes, train_success=f"{np.mean(recent):.2f}")
            if self.frames >= next_log:
                self._log(interval)
                interval, next_log = _Interval(), next_log + cfg.log_every
            if self.frames >= next_eval:
                self.evaluate_and_log(bar)
                next_eval += cfg.eval_every
                interval.start = time.perf_counter()
            if done and self.frames >= next_checkpoint:
                self._save_state()
                next_checkpoint = _every(self.frames, cfg.checkpoint_every)

    def _act_and_learn(self) -> bool:
        """One env step, then the learner steps the schedule allows; returns whether the episode ended."""
        step = self.actor.step()
        self.frames += 1
        num_updates = self.stack.learn(self.frames)
        self.learner_steps += num_updates
        if num_updates:
            self.actor.update_weights(self.learner.policy_state())
        if step.episode_done:
            self.episodes += 1
        return step.episode_done

    def _log(self, interval: _Interval) -> None:
        row = {**self.stack.metrics.mean(), **interval.row()}
        row["charts/episodes"] = self.episodes
        row["charts/learner_steps"] = self.learner_steps
        self.logger.write(self.frames, row)
        self.stack.metrics.reset()

    def _finish(self) -> None:
        if not self.evaluations or self.evaluations[-1]["frames"] != self.frames:
            self.evaluate_and_log()
        self._save_policy("final")
        self._save_state()
        self.logger.close()
        self.env.close()

    def summary(self) -> dict[str, Any]:
        """The run's key figures, and what the residual saw, the learner and the preset."""
        first, last = self.evaluations[0], self.evaluations[-1]
        best = max(self.evaluations, key=lambda e: e["success_rate"])
        return {
            "task": self.task,
            "method": "residual",
            "residual_inputs": describe_inputs(self.cfg, self._feature_dim),
            "learner": "dmpo",
            "preset": self.preset,
            "frames": self.frames,
            "episodes": self.episodes,
            "learner_steps": self.learner_steps,
            "initial_success": first["success_rate"],
            "final_success": last["success_rate"],
            "final_ci95": last["ci95"],
            "best_success": best["success_rate"],
            "best_frames": best["frames"],
            "run_dir": str(self.run.path),
            "base_run": str(self.base_id),
        }
