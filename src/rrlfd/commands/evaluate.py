"""``rrlfd eval``: evaluate a BC or residual run (or an expert) on the fixed held-out initial states."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

from rrlfd.eval.protocol import DEFAULT_EVAL_EPISODES, DEFAULT_EVAL_SEED, default_eval_dir
from rrlfd.utils import print_json_line


@dataclass(frozen=True)
class Args:
    """Evaluate a policy on the held-out initial states (seeds 5000-5099 by default), deterministically."""

    policy: str
    """A run directory (from `rrlfd train-bc` or `rrlfd train-residual`) or `expert`."""
    task: str | None = None
    """Task name; optional for a run directory (checked against the run's task)."""
    expert: Path | None = None
    """Expert policy file, for `--policy expert` on Adroit tasks."""
    episodes: int = DEFAULT_EVAL_EPISODES
    """Number of episodes."""
    seed: int = DEFAULT_EVAL_SEED
    """Seed of the first episode; episode e uses seed + e."""
    workers: int = 0
    """Worker processes (0: one per core)."""
    num_envs: int = 0
    """Envs each worker steps together, with one batched policy call per step (0: a batch for a BC policy or a
    residual on one, one env for any other; 1: one episode at a time)."""
    video: Path | None = None
    """Directory for MP4s of the first `num-videos` episodes."""
    num_videos: int = 5
    """How many episodes to film when `--video` is given."""
    out: Path | None = None
    """Where to write `episodes.csv` and `summary.json` (default: RUN/eval/seed{seed}_n{episodes})."""
    progress: bool = True
    """Show a progress bar on stderr."""


def run(args: Args) -> dict[str, Any]:
    """Evaluate and print the summary line."""
    from tqdm import tqdm

    from rrlfd.errors import ConfigError
    from rrlfd.eval.protocol import EvalConfig, evaluate_policy
    from rrlfd.policies import describe_run, resolve_policy

    if args.episodes < 1:
        raise ConfigError(f"`--episodes` must be at least 1; got {args.episodes}.")
    task, factory, env_kwargs = resolve_policy(args.policy, args.task, args.expert)
    cfg = EvalConfig(
        episodes=args.episodes,
        seed=args.seed,
        workers=args.workers,
        num_envs=args.num_envs,
        video_dir=args.video,
        num_videos=args.num_videos,
    )
    out = args.out
    if out is None and args.policy != "expert":
        out = default_eval_dir(Path(args.policy), args.seed, args.episodes)
    with tqdm(
        total=args.episodes, desc=f"eval {task}", unit="ep", leave=False, disable=not args.progress
    ) as bar:

        def progress(result: Any) -> None:
            bar.update(1)
            bar.set_postfix(success=result.success)

        result = evaluate_policy(task, env_kwargs, factory, cfg, progress=progress)
    if out is None:
        summary = {**result.summary(), "videos": [str(v) for v in result.videos]}
    else:
        summary = {key: value for key, value in result.save(out).items() if key != "per_seed_success"}
    described = {} if args.policy == "expert" else describe_run(Path(args.policy))
    summary = {"policy": args.policy, **described, **summary}
    print_json_line(summary)
    return summary
