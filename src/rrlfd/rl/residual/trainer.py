"""Residual training: DMPO (or TD3) on the frozen base's features, evaluated by a callable given, resumable.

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
import sys
import time
from collections import deque
from collections.abc import Callable, Mapping
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
import torch

from rrlfd import checkpoint as ckpt
from rrlfd import runs
from rrlfd.base_policy import BasePolicy
from rrlfd.envs import Policy, get_task
from rrlfd.envs.vector import EnvPool
from rrlfd.errors import ConfigError, DataError, RrlfdError
from rrlfd.machine import machine_name
from rrlfd.metrics import MetricsLogger
from rrlfd.rl.adders import TransitionBuffer
from rrlfd.rl.encoders import ObservationNet, PixelLayout, make_encoder
from rrlfd.rl.finetune import bc_network_of, bc_policy_shape, init_policy_from_bc
from rrlfd.rl.learner_runner import ConcurrentLearner, InlineLearner
from rrlfd.rl.learners import LEARNER_CONFIGS, LearnerConfig, learner_name
from rrlfd.rl.learning import ACTOR_SEED_OFFSET, LearningStack
from rrlfd.rl.replay import MixedReplay, ReplayBuffer
from rrlfd.rl.residual.actor import (
    ActorSpec,
    BaseBatch,
    EpisodeStats,
    ResidualActor,
    ResidualGate,
    make_pool,
    residual_base,
)
from rrlfd.rl.residual.agent import ResidualActionMap, residual_observation
from rrlfd.rl.residual.checkpoint import RESIDUAL_KIND, load_residual_policy, save_residual_checkpoint
from rrlfd.rl.residual.config import ResidualConfig, describe_inputs, method_name, policy_inputs
from rrlfd.rl.residual.demos import demo_transitions
from rrlfd.utils import StopRequest, stop_at_a_safe_point

_STATE_VERSION = 2  # 2: the actor's state (sampler, seed, per-env adders) in one entry
REPLAY_FILE = "replay.npz"
EVAL_HISTORY_FILE = "evaluations.json"
EVAL_DIR = "eval"
_DEMO_SEED_OFFSET = 3  # the demo buffer's sampler: seed + 3 (the replay's is seed + 2)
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


def _residual_obs_dim(bases: BaseBatch, pool: EnvPool, seed: int) -> int:
    """O, from the base's outputs at a first observation."""
    obs = pool.reset([0], [seed])
    bases.reset(0, pool.env_view(0))
    return int(residual_observation(bases.outputs(obs, [0])).shape[-1])


def _episode_row(ep: EpisodeStats) -> tuple[float, int, bool, float]:
    return ep.total_reward, ep.length, ep.success, float(np.mean(ep.residual_abs))


def _say_replay_memory(replay: ReplayBuffer, pixels: bool) -> int:
    """The replay's bytes when full, said up front for a run with frames in its replay."""
    size = int(replay.nbytes)
    if pixels:
        full = f"{size / 2**30:.2f} GiB when full"
        print(f"replay: up to {replay.capacity} transitions, {full} (frames as uint8)", file=sys.stderr)
    return size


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
        learner_cfg: the settings of the learner ``cfg.learner`` names (``DMPOConfig`` or ``TD3Config``).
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
        learner_cfg: LearnerConfig,
        evaluate: Evaluator,
        *,
        base_id: str | None = None,
        preset: str | None = None,
    ) -> None:
        self.run = runs.RunDir(Path(run_dir))
        if learner_name(learner_cfg) != cfg.learner:
            raise ConfigError(
                f"`learner` is {cfg.learner!r} but the learner settings are a {type(learner_cfg).__name__}; "
                f"pass the {LEARNER_CONFIGS[cfg.learner].__name__} of the {cfg.learner} learner."
            )
        if cfg.init_from_bc:  # the policy's layers are the BC head's, to copy it in
            learner_cfg = replace(learner_cfg, **bc_policy_shape(bc_network_of(base_factory())))
        self.task, self.cfg, self.learner_cfg = get_task(task).name, cfg, learner_cfg
        self.env_kwargs, self.base_factory, self._evaluate = dict(env_kwargs), base_factory, evaluate
        self.base_id, self.preset = base_id, preset
        new_dir = not self.run.config.exists()
        self.resuming = self._claim_run_dir()
        self.frames = self.episodes = 0
        self.evaluations: list[dict[str, Any]] = []
        self.train_seconds = 0.0  # acting and learning time of this call, evaluations excluded
        self.demo_stats: dict[str, Any] = {}  # with demo mixing: how the demos replayed
        try:
            self._build_actor()
        except RrlfdError:  # settings refused while building (a replay too big): the directory stays free
            if new_dir:
                self.run.config.unlink(missing_ok=True)
                self.run.run_info.unlink(missing_ok=True)
            raise
        self.runner = self._build_runner(self._load_state() if self.resuming else 0)
        self.logger = MetricsLogger(
            self.run.metrics,
            self.run.tensorboard,
            step_key="env_steps",
            resume_after=self.frames if self.resuming else None,
        )

    def _build_actor(self) -> None:
        """The envs, the base (as the residual sees it), the learning stack and the actor(s) feeding it."""
        cfg = self.cfg
        remote, env_kwargs = cfg.backend == "ray", self._train_env_kwargs()
        self.inputs = policy_inputs(cfg)
        make_base = functools.partial(residual_base, self.base_factory, self.task, self.inputs)
        # Local: the actor's own bases and envs; Ray: a one-env probe of the shapes, closed once known.
        num_envs = 1 if remote else cfg.num_envs
        bases = BaseBatch(make_base, num_envs)
        pool = make_pool(self.task, env_kwargs, num_envs, cfg.env_runner, bases.stateless)
        self.base = bases.first
        # F of the base itself (the wrapper of ``with_residual_inputs`` reports 0 when it drops the features).
        self._feature_dim = int(getattr(self.base, "base", self.base).feature_dim)
        space = pool.action_space
        self.action_map = ResidualActionMap(
            action_std=np.asarray(torch.as_tensor(self.base.action_std).cpu(), np.float32),
            gripper_index=get_task(self.task).gripper_index,
            residual_scale=cfg.residual_scale,
            low=np.asarray(space.low, np.float32),
            high=np.asarray(space.high, np.float32),
        )
        low, high = self.action_map.critic_bounds()
        obs_dim = _residual_obs_dim(bases, pool, cfg.train_seed)
        observation = self._observation_net(pool, obs_dim)
        self.stack = LearningStack.build(
            self.learner_cfg, obs_dim, int(space.shape[0]), frames=cfg.frames, seed=cfg.seed,
            device=cfg.device, action_low=low, action_high=high, observation=observation,
        )  # fmt: skip
        if cfg.init_from_bc:
            inner = getattr(self.stack.learner.policy, "inner", self.stack.learner.policy)
            init_policy_from_bc(inner, bc_network_of(self.base))
            self.stack.learner.sync_targets()
        self.replay_bytes = _say_replay_memory(self.stack.replay, observation is not None)
        if cfg.demos is not None:
            self.stack.replay = self._demo_replay(make_base, env_kwargs)
        self.learner, self.replay = self.stack.learner, self.stack.replay
        self.buffer = TransitionBuffer()
        actors = cfg.actors if remote else 1  # each actor gates by its own frames: its share of the run's
        gate = ResidualGate(cfg.base_only_frames // actors, cfg.exploration_ramp_frames // actors)
        spec = ActorSpec(
            self.task, env_kwargs, self.base_factory, self.inputs, cfg.num_envs,
            cfg.env_runner, self.action_map, self.learner.policy, self.learner_cfg.n_step,
            self.learner_cfg.discount, cfg.seed + ACTOR_SEED_OFFSET, cfg.train_seed, cfg.bootstrap_time_limit,
            gate,
        )  # fmt: skip
        if remote:
            from rrlfd.rl.residual.ray_actors import RayActors

            pool.close()
            self.actor: ResidualActor | RayActors = RayActors(spec, cfg.actors, self.buffer)
        else:
            self.actor = spec.build(self.buffer, bases, pool)

    def _observation_net(self, pool: EnvPool, obs_dim: int) -> Callable[[], ObservationNet] | None:
        """Builds the trainable encoder of the camera frames the policy sees (None: ``frozen``)."""
        if self.cfg.encoder == "frozen":
            return None
        image_key = get_task(self.task).image_key
        space = pool.observation_space.spaces.get(image_key)
        if space is None:
            raise ConfigError(
                f"`encoder {self.cfg.encoder}` learns from camera frames, but the envs have no "
                f"`{image_key}`; give the run a camera (a BC base's, or `--image-size` for RL from scratch)."
            )
        bc_encoder = None
        margin = 0
        if self.cfg.encoder == "bc":
            network = bc_network_of(self.base)
            bc_encoder = network.encoder
            margin = int(getattr(self.base, "base", self.base).observation.crop_margin)
        start = self.action_map.action_std.shape[0] if self.cfg.predict_residual else 0
        layout = PixelLayout(start, tuple(space.shape), image_key, margin)
        name = self.cfg.encoder

        def build() -> ObservationNet:  # after the stack's seeding, so that the run is its seed's
            return ObservationNet(layout, obs_dim, make_encoder(name, layout, bc_encoder), name)

        return build

    def _demo_replay(self, make_base: Callable[[], BasePolicy], env_kwargs: dict[str, Any]) -> MixedReplay:
        """The online replay with ``demo_fraction`` of each batch from the demos replayed through the base."""
        cfg = self.cfg
        assert cfg.demos is not None
        demos = demo_transitions(
            self.task, env_kwargs, cfg.demos, make_base, self.action_map, self.learner_cfg.n_step,
            self.learner_cfg.discount, cfg.demo_episodes, bootstrap_time_limit=cfg.bootstrap_time_limit,
            seed=cfg.seed + _DEMO_SEED_OFFSET,
        )  # fmt: skip
        self.demo_stats = demos.to_dict()
        return MixedReplay(self.stack.replay, demos.buffer, cfg.demo_fraction)

    def _build_runner(self, learner_steps: int) -> InlineLearner:
        cfg = self.cfg
        args = (self.stack, self.buffer, self.actor.update_weights, cfg.weight_sync_every, learner_steps)
        if cfg.learner_thread:
            return ConcurrentLearner(*args, error_steps=cfg.rate_error_steps, threads=cfg.learner_threads)
        return InlineLearner(*args)

    @property
    def learner_steps(self) -> int:
        """Learner steps taken so far."""
        return self.runner.steps

    def _claim_run_dir(self) -> bool:
        """Check that the run directory is new or holds this run, record the run; True if it resumes."""
        identity = {
            "kind": RESIDUAL_KIND,
            "task": self.task,
            "base_run": str(self.base_id),
            "env": self.env_kwargs,
            "residual": asdict(self.cfg),
            self.cfg.learner: asdict(self.learner_cfg),
        }
        # Where envs step and how many threads work change the wall time, not the results; the budget and
        # its evaluation points may grow (a resumed run trains on); a stopped run may see more NaN steps.
        ignore = (
            "residual.eval_workers",
            "residual.eval_frames",
            "residual.env_runner",
            "residual.learner_threads",
            "residual.frames",
            f"{self.cfg.learner}.max_nonfinite_updates",
        )
        learner_defaults = asdict(LEARNER_CONFIGS[self.cfg.learner]())
        defaults = {"residual": asdict(ResidualConfig()), self.cfg.learner: learner_defaults}
        same_run = runs.check_same_run(self.run, identity, ignore=ignore, defaults=defaults)
        runs.write_yaml(self.run.config, {**identity, "preset": self.preset})
        runs.write_run_info(self.run, RESIDUAL_KIND, self.task, self.env_kwargs)
        return same_run and self.run.train_state.is_file()

    def _train_env_kwargs(self) -> dict[str, Any]:
        kwargs = dict(self.env_kwargs)
        if self.cfg.reward != "sparse":  # the envs' default; a sparse run's envs stay as its base's
            kwargs["reward"] = self.cfg.reward
        if get_task(self.task).suite == "adroit":
            kwargs["end_on_success"] = self.cfg.end_on_success
        return kwargs

    # ------------------------------------------------------------------------------------ state

    def _save_state(self) -> None:
        with self.runner.pause():
            self.replay.save(self.run.path / REPLAY_FILE)
            ckpt.save_state(
                self.run.train_state,
                {
                    "version": _STATE_VERSION,
                    "frames": self.frames,
                    "episodes": self.episodes,
                    "learner_steps": self.runner.steps,
                    "actor": self.actor.state_dict(),
                    "learner": self.learner.state_dict(),
                    "torch_rng": torch.get_rng_state(),
                    "evaluations": self.evaluations,
                },
            )
            self._save_policy("latest")

    def _load_state(self) -> int:
        """Restore the resumable state; returns the learner steps taken."""
        state = ckpt.load_state(self.run.train_state)
        if state.get("version") == 1:  # before N envs: the one actor's sampler and next seed
            actor = {"generator": state["actor_generator"], "next_episode_seed": state["next_episode_seed"]}
            state = {**state, "version": _STATE_VERSION, "actor": {**actor, "adders": None}}
        if state.get("version") != _STATE_VERSION:
            raise DataError(
                f"{self.run.train_state} has state version {state.get('version')!r}, expected "
                f"{_STATE_VERSION}; start a new run with another `--out`."
            )
        self.learner.load_state_dict(state["learner"])
        self.replay.load(self.run.path / REPLAY_FILE)
        self.frames, self.episodes = int(state["frames"]), int(state["episodes"])
        self.actor.load_state_dict(state["actor"])  # the interrupted episodes' transitions land in the buffer
        self.actor.update_weights(self.learner.policy_state())
        torch.set_rng_state(state["torch_rng"])
        self.evaluations = list(state["evaluations"])
        return int(state["learner_steps"])

    def _save_policy(self, name: str) -> Path:
        return save_residual_checkpoint(
            self.run.checkpoint(name),
            self.learner.policy,
            learner=self.learner_cfg,
            action_map=self.action_map,
            task=self.task,
            base_run=self.base_id,
            frames=self.frames,
            inputs=self.inputs,
            residual_inputs=describe_inputs(self.cfg, self._feature_dim),
            method=method_name(self.cfg, self.base_id),
        )

    # ------------------------------------------------------------------------------------ evaluation

    def evaluate_and_log(self, progress: Any = None) -> dict[str, Any]:
        """Evaluate the current policy (base + mean residual) with the given evaluator and log the result."""
        name = f"residual_{self.frames:09d}"
        with self.runner.pause():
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
            with stop_at_a_safe_point() as stop:
                self._run_frames(bar, stop)
        except BaseException:
            self.actor.close()  # the env workers and Ray actors end with the run
            raise
        finally:
            bar.close()
            self.runner.close()
        self._finish()
        summary = self.summary()
        summary["seconds_this_call"] = round(time.perf_counter() - start, 1)
        summary["frames_this_call"] = self.frames - start_frames
        summary["train_frames_per_s"] = round(summary["frames_this_call"] / max(self.train_seconds, 1e-9), 1)
        summary["machine"] = machine_name()  # of this call: its frames per second are this machine's
        return summary

    def _run_frames(self, bar: Any, stop: StopRequest) -> None:
        """Act, learn, log, evaluate and checkpoint on schedule until the budget is spent or ``stop``."""
        cfg = self.cfg
        next_eval, next_log = self._next_eval(), _every(self.frames, cfg.log_every)
        next_checkpoint = _every(self.frames, cfg.checkpoint_every)
        recent: deque[bool] = deque(maxlen=_RECENT_EPISODES)
        interval = _Interval()
        while self.frames < cfg.frames:
            started = time.perf_counter()
            finished = self._act_and_learn()
            self.train_seconds += time.perf_counter() - started
            interval.frames += self.actor.num_envs
            bar.update(self.actor.num_envs)
            for ep in finished:
                recent.append(ep.success)
                interval.episodes.append(_episode_row(ep))
            if finished:
                bar.set_postfix(episodes=self.episodes, train_success=f"{np.mean(recent):.2f}")
            if self.frames >= next_log:
                self._log(interval)
                interval, next_log = _Interval(), _every(self.frames, cfg.log_every)
            if self.frames >= next_eval:
                self.evaluate_and_log(bar)
                next_eval = self._next_eval()
                interval.start = time.perf_counter()
            # One env: at an episode end, so that resuming continues the same run; N envs: any step (the
            # running episodes end as truncations on resume).
            if self.frames >= next_checkpoint and (finished or self.actor.num_envs > 1):
                self._save_state()
                next_checkpoint = _every(self.frames, cfg.checkpoint_every)
            # Ctrl-C or SIGTERM: save and stop where a checkpoint may be (one env: its episode's end, a few
            # seconds on, so that the run resumes exactly; a second signal stops at once).
            if stop.requested and (finished or self.actor.num_envs > 1):
                self._save_state()
                raise KeyboardInterrupt

    def _next_eval(self) -> int:
        """The frame count of the next evaluation: the next of ``eval_frames``, else of ``eval_every``."""
        if self.cfg.eval_frames:
            return min((f for f in self.cfg.eval_frames if f > self.frames), default=self.cfg.frames)
        return _every(self.frames, self.cfg.eval_every)

    def _act_and_learn(self) -> list[EpisodeStats]:
        """One step of every env, then the learner steps the schedule allows; returns the episodes ended."""
        finished = self.actor.step()
        self.frames += self.actor.num_envs
        self.episodes += len(finished)
        self.runner.observe(self.frames)
        return finished

    def _log(self, interval: _Interval) -> None:
        row = {**self.runner.take_metrics(), **interval.row()}
        row["charts/episodes"] = self.episodes
        row["charts/learner_steps"] = self.learner_steps
        self.logger.write(self.frames, row)

    def _finish(self) -> None:
        if not self.evaluations or self.evaluations[-1]["frames"] != self.frames:
            self.evaluate_and_log()
        self._save_policy("final")
        self._save_state()
        self.logger.close()
        self.actor.close()

    def summary(self) -> dict[str, Any]:
        """The run's key figures, and what the residual saw, the learner and the preset."""
        first, last = self.evaluations[0], self.evaluations[-1]
        best = max(self.evaluations, key=lambda e: e["success_rate"])
        return {
            "task": self.task,
            "method": method_name(self.cfg, self.base_id),
            "residual_inputs": describe_inputs(self.cfg, self._feature_dim),
            "replay_bytes": self.replay_bytes,
            "learner": self.cfg.learner,
            "preset": self.preset,
            "backend": self.cfg.backend,
            "actors": self.cfg.actors if self.cfg.backend == "ray" else 1,
            "num_envs": self.cfg.num_envs,
            "learner_thread": self.cfg.learner_thread,
            **self.demo_stats,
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
