"""``rrlfd collect``: record successful expert demonstrations into an HDF5 dataset."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

from rrlfd.utils import print_json_line


@dataclass(frozen=True)
class Args:
    """Roll out the task's expert, keep only successful episodes and write them to an HDF5 dataset.

    UR5 tasks use their scripted expert (each demo recorded from `--viewpoints` cameras); Adroit tasks need a
    state-based expert policy (`--expert`). Seeds `--seed`, `--seed`+1, ... are tried until `--episodes`
    successes; failed seeds are skipped and counted.
    """

    task: str
    """Task name (see `rrlfd envs`)."""
    episodes: int
    """Number of successful episodes to record."""
    out: Path
    """The HDF5 dataset to write (an existing file needs `--append`)."""
    image_size: int | None = None
    """Camera resolution (default: the env's, UR5 240 and Adroit 128; the dataset's with `--append`)."""
    viewpoints: int | None = None
    """Camera views per step: view 0 is the default camera, the others random per episode (default 5 for UR5;
    Adroit records 1)."""
    seed: int | None = None
    """First reset seed (default 0, or after the dataset's largest seed with `--append`)."""
    workers: int = 1
    """Worker processes rolling out episodes (the kept episodes do not depend on it)."""
    expert: Path | None = None
    """Expert policy file for Adroit tasks (a DAPG pickle or an rrlfd state policy)."""
    append: bool = False
    """Add the episodes to an existing dataset of the same task, image size, views, expert and camera."""
    max_attempts: int | None = None
    """Give up after this many attempts (default: 10 per requested episode, plus 10)."""
    max_episode_steps: int | None = None
    """Override the task's horizon while recording (default: the registry's)."""
    camera: str | None = None
    """Camera: UR5 `mime` (the paper's) or `workspace` (closer, for low resolutions); Adroit a camera name
    (default: the task's, or the dataset's with `--append`)."""
    progress: bool = True
    """Show a progress bar on stderr."""


def run(args: Args) -> dict[str, Any]:
    """Collect the demos and print the summary line."""
    from rrlfd.data.collect import CollectConfig, collect_demos

    config = CollectConfig(
        task=args.task,
        episodes=args.episodes,
        out=args.out,
        image_size=args.image_size,
        viewpoints=args.viewpoints,
        seed=args.seed,
        workers=args.workers,
        expert=args.expert,
        append=args.append,
        max_attempts=args.max_attempts,
        max_episode_steps=args.max_episode_steps,
        camera=args.camera,
    )
    summary = collect_demos(config, progress=args.progress).to_dict()
    print_json_line(summary)
    return summary
