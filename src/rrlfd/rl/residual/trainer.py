"""Residual training: DMPO on the frozen base's features, evaluated with the shared protocol, resumable.

The loop (spec 5.6): one actor steps the env with base + sampled residual and feeds n-step transitions into
the replay; the learner takes Acme's scheduled steps (one per ``batch_size / samples_per_insert`` env steps
after ``min_observations``) and the actor receives the new policy weights. Evaluation (deterministic: base +
mean residual, on the fixed held-out seeds) runs at frame 0, before any learning, then every ``eval_every``
frames and at the end. The resumable state (learner, replay, counters, generators) is saved at episode ends
every ``checkpoint_every`` frames, so an interrupted run continues where its last save left it.
"""

from __future__ import annotations

import functools
import time
from collections import deque
from dataclasses import asdict
from pathlib import Path
from typing import Any

import numpy as np
import torch

from rrlfd import checkpoint as ckpt
from rrlfd import runs
from rrlfd.base_policy import BasePolicy
from rrlfd.envs import get_task, make_env
from rrlfd.errors import ConfigError, DataError
from rrlfd.eval.protocol import EvalConfig, evaluate
from rrlfd.logging import MetricsLogger
from rrlfd.rl.dmpo.config import DMPOConfig
from rrlfd.rl.dmpo.learner import DMPOLearner
from rrlfd.rl.dmpo.networks import make_dmpo_networks
from rrlfd.rl.replay import NStepTransitionAdder, ReplayBuffer
from rrlfd.rl.residual.agent import ResidualActionMap, ResidualActor, residual_observation
from rrlfd.rl.residual.checkpoint import RESIDUAL_KIND, load_residual_policy, save_residual_checkpoint
from rrlfd.rl.residual.config import ResidualConfig
from rrlfd.rl.residual.visible_state import with_residual_inputs
from rrlfd.rl.schedule import UpdateSchedule
from rrlfd.utils import seed_everything

_STATE_VERSION = 1
REPLAY_FILE = "replay.npz"
EVAL_HISTORY_FILE = "evaluations.json"
_RECENT_EPISODES = 20  # training success rate in the progress bar is over this many episodes


def _load_base(base_run: Path, device: str) -> tuple[BasePolicy, dict[str, Any], str]:
    """Load the frozen BC policy of ``base_run`` with its env settings and task."""
    from rrlfd.bc.policy import load_bc_policy
    from rrlfd.eval.policies import read_run_info

    info = read_run_info(base_run)
    if info["kind"] != "bc":
        raise ConfigError(f"`--bc {base_run}` is a {info['kind']!r} run; pass a run of `rrlfd train-bc`.")
    return load_bc_policy(base_run, device=device), dict(info.get("env", {})), info["task"]


class ResidualTrainer:
    """Train a residual policy on top of a frozen base.

    Args:
        run_dir: the run directory (created, or resumed if it holds the same run).
        base: the frozen base policy (as it is: the trainer adds or drops what ``cfg.visible_state``
            and ``cfg.base_features`` say).
        task: the task name.
        env_kwargs: ``make_env`` keyword arguments the base needs (written to ``run.json``).
        cfg: residual settings.
        dmpo: DMPO settings.
        base_run: the base's run directory (recorded, and used by ``rrlfd eval`` to rebuild the base), or
            ``None`` for a base that is not a run (e.g. a scripted controller in tests).
        base_factory: builds the base in evaluation workers (picklable); default: load ``base_run``.
    """

    def __init__(
        self,
        run_dir: Path,
        base: BasePolicy,
        task: str,
        env_kwargs: dict[str, Any],
        cfg: ResidualConfig,
        dmpo: DMPOConfig,
        base_run: Path | None = None,
        base_factory: Any = None,
    ) -> None:
        self.run = runs.RunDir(Path(run_dir))
        self.task, self.cfg, self.dmpo = get_task(task).name, cfg, dmpo
        # The base as the residual sees it (with the object positions under visible_state "full", without
        # the features under base_features=False).
        self.base = with_residual_inputs(base, self.task, cfg.visible_state, cfg.base_features)
        self.env_kwargs = dict(env_kwargs)
        self.base_run = None if base_run is None else Path(base_run).resolve()
        self.base_factory = base_factory
        identity = {
            "kind": RESIDUAL_KIND,
            "task": self.task,
            "base_run": str(self.base_run),
            "env": self.env_kwargs,
            "residual": asdict(cfg),
            "dmpo": asdict(dmpo),
        }
        # How many processes evaluate changes the wall time, not the results: resuming may change it.
        same_run = runs.check_same_run(self.run, identity, ignore=("residual.eval_workers",))
        self.resuming = same_run and self.run.train_state.is_file()
        runs.write_yaml(self.run.config, identity)
        runs.write_run_info(self.run, RESIDUAL_KIND, self.task, self.env_kwargs)

        seed_everything(cfg.seed)
        train_kwargs = dict(self.env_kwargs)
        if get_task(self.task).suite == "adroit":
            train_kwargs["end_on_success"] = cfg.end_on_success
        self.env = make_env(self.task, **train_kwargs)
        space = self.env.action_space
        self.action_map = ResidualActionMap(
            action_std=np.asarray(torch.as_tensor(self.base.action_std).cpu(), np.float32),
            gripper_index=get_task(self.task).gripper_index,
            residual_scale=cfg.residual_scale,
            low=np.asarray(space.low, np.float32),
            high=np.asarray(space.high, np.float32),
        )
        obs_dim = self._residual_obs_dim()
        action_dim = int(space.shape[0])
        low, high = self.action_map.critic_bounds()
        networks = make_dmpo_networks(obs_dim, action_dim, dmpo, action_low=low, action_high=high)
        self.learner = DMPOLearner(dmpo, networks, device=cfg.device, seed=cfg.seed)
        self.replay = ReplayBuffer(
            obs_dim, action_dim, capacity=min(dmpo.max_replay_size, cfg.frames), seed=cfg.seed + 2
        )
        adder = NStepTransitionAdder(self.replay, dmpo.n_step, dmpo.discount)
        self.actor = ResidualActor(
            self.env,
            self.base,
            self.learner.policy,
            self.action_map,
            adder,
            cfg.seed + 1,
            cfg.train_seed,
            bootstrap_time_limit=cfg.bootstrap_time_limit,
        )
        self.schedule = UpdateSchedule.from_rates(
            dmpo.batch_size, dmpo.min_replay_size, dmpo.samples_per_insert
        )
        self.frames = 0
        self.episodes = 0
        self.learner_steps = 0
        self.evaluations: list[dict[str, Any]] = []
        if self.resuming:
            self._load_state()
        self.logger = MetricsLogger(
            self.run.metrics,
            self.run.tensorboard,
            step_key="env_steps",
            resume_after=self.frames if self.resuming else None,
        )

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
            base_run=self.base_run,
            frames=self.frames,
            visible_state=self.cfg.visible_state,
            base_features=self.cfg.base_features,
        )

    # ------------------------------------------------------------------------------------ evaluation

    def evaluate(self, progress: Any = None) -> dict[str, Any]:
        """Evaluate the current policy (base + mean residual) on the held-out seeds and log the result."""
        name = f"residual_{self.frames:09d}"
        self._save_policy(name)
        factory = functools.partial(
            load_residual_policy, self.run.path, checkpoint=name, base_factory=self.base_factory
        )
        cfg = EvalConfig(
            episodes=self.cfg.eval_episodes, seed=self.cfg.eval_seed, workers=self.cfg.eval_workers
        )
        if progress is not None:
            progress.set_description(f"evaluating at {self.frames} frames")
        result = evaluate(self.task, self.env_kwargs, factory, cfg)
        result.write_csv(self.run.path / "eval" / f"{name}.csv")
        low, high = result.ci95
        record = {
            "frames": self.frames,
            "success_rate": result.success_rate,
            "ci95": [low, high],
            "mean_success_length": result.mean_success_length,
            "episodes": len(result.episodes),
            "seconds": round(result.seconds, 1),
        }
        self.evaluations.append(record)
        runs.write_json(self.run.path / EVAL_HISTORY_FILE, {"evaluations": self.evaluations})
        self.logger.write(
            self.frames,
            {
                "eval/success_rate": result.success_rate,
                "eval/ci95_low": low,
                "eval/ci95_high": high,
                "eval/mean_success_length": result.mean_success_length,
            },
        )
        if progress is not None:
            progress.set_description("training")
        return record

    # ------------------------------------------------------------------------------------ training

    def train(self, progress: bool = True) -> dict[str, Any]:
        """Run until ``cfg.frames`` env steps, then evaluate a last time; returns the summary."""
        from tqdm import tqdm

        cfg, dmpo = self.cfg, self.dmpo
        start = time.perf_counter()
        start_frames = self.frames
        bar = tqdm(total=cfg.frames, initial=self.frames, unit="frame", desc="training", disable=not progress)
        if not self.evaluations and self.frames == 0 and cfg.eval_at_start:
            self.evaluate(bar)
        next_eval = (self.frames // cfg.eval_every + 1) * cfg.eval_every
        next_checkpoint = (self.frames // cfg.checkpoint_every + 1) * cfg.checkpoint_every
        next_log = (self.frames // cfg.log_every + 1) * cfg.log_every
        sums: dict[str, torch.Tensor] = {}
        num_metrics = 0
        recent = deque(maxlen=_RECENT_EPISODES)
        finished: list[tuple[float, int, bool, float]] = []
        interval_start, interval_frames = time.perf_counter(), 0
        try:
            while self.frames < cfg.frames:
                step = self.actor.step()
                self.frames += 1
                interval_frames += 1
                bar.update(1)
                num_updates = self.schedule.num_learner_steps(self.frames)
                for _ in range(num_updates):
                    metrics = self.learner.update(self.replay.sample(dmpo.batch_size, self.learner.device))
                    for key, value in metrics.items():
                        sums[key] = sums[key] + value if key in sums else value.clone()
                    num_metrics += 1
                self.learner_steps += num_updates
                if num_updates:
                    self.actor.update_weights(self.learner.policy_state())
                if step.episode_done:
                    ep = self.actor.episode
                    self.episodes += 1
                    recent.append(ep.success)
                    finished.append((ep.total_reward, ep.length, ep.success, float(np.mean(ep.residual_abs))))
                    bar.set_postfix(episodes=self.episodes, train_success=f"{np.mean(recent):.2f}")
                if self.frames >= next_log:
                    elapsed = time.perf_counter() - interval_start
                    row = {k: (v / num_metrics).item() for k, v in sums.items()}
                    if finished:
                        returns, lengths, successes, magnitudes = zip(*finished, strict=True)
                        row.update(
                            {
                                "train/episode_return": float(np.mean(returns)),
                                "train/episode_length": float(np.mean(lengths)),
                                "train/success_rate": float(np.mean(successes)),
                                "train/residual_abs": float(np.mean(magnitudes)),
                            }
                        )
                    row.update(
                        {
                            "charts/sps": interval_frames / max(elapsed, 1e-9),
                            "charts/episodes": self.episodes,
                            "charts/learner_steps": self.learner_steps,
                        }
                    )
                    self.logger.write(self.frames, row)
                    sums, num_metrics, finished = {}, 0, []
                    interval_start, interval_frames = time.perf_counter(), 0
                    next_log += cfg.log_every
                if self.frames >= next_eval:
                    self.evaluate(bar)
                    next_eval += cfg.eval_every
                    interval_start = time.perf_counter()
                if step.episode_done and self.frames >= next_checkpoint:
                    self._save_state()
                    next_checkpoint = (self.frames // cfg.checkpoint_every + 1) * cfg.checkpoint_every
        finally:
            bar.close()
        if not self.evaluations or self.evaluations[-1]["frames"] != self.frames:
            self.evaluate()
        self._save_policy("final")
        self._save_state()
        self.logger.close()
        self.env.close()
        first, last = self.evaluations[0], self.evaluations[-1]
        best = max(self.evaluations, key=lambda e: e["success_rate"])
        return {
            "task": self.task,
            "frames": self.frames,
            "episodes": self.episodes,
            "learner_steps": self.learner_steps,
            "initial_success": first["success_rate"],
            "final_success": last["success_rate"],
            "final_ci95": last["ci95"],
            "best_success": best["success_rate"],
            "best_frames": best["frames"],
            "seconds_this_call": round(time.perf_counter() - start, 1),
            "frames_this_call": self.frames - start_frames,
            "run_dir": str(self.run.path),
            "base_run": str(self.base_run),
        }


def train_residual(
    base_run: Path, run_dir: Path, cfg: ResidualConfig, dmpo: DMPOConfig, task: str | None = None,
    progress: bool = True,
) -> dict[str, Any]:  # fmt: skip
    """Train a residual policy on the frozen BC policy of ``base_run`` and write the run to ``run_dir``.

    Args:
        base_run: a run directory of ``rrlfd train-bc``.
        run_dir: where the residual run goes (resumed if it holds the same run).
        cfg: residual settings.
        dmpo: DMPO settings.
        task: checked against the BC run's task if given.
        progress: show a progress bar.

    Returns:
        The summary (success at frame 0 and at the end, frames, time, paths).
    """
    base, env_kwargs, base_task = _load_base(Path(base_run), device="cpu")
    if task is not None and get_task(task).name != base_task:
        raise ConfigError(f"the BC run {base_run} was trained on {base_task!r}, not {task!r}; fix `--task`.")
    trainer = ResidualTrainer(run_dir, base, base_task, env_kwargs, cfg, dmpo, base_run=Path(base_run))
    return trainer.train(progress=progress)
