"""``rrlfd ingest minari``: re-render a Minari dataset already on disk in our env and store it as HDF5."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

from tyro.conf import Positional

from rrlfd.utils import print_json_line


@dataclass(frozen=True)
class Args:
    """Re-render a local Minari dataset in the task's env and store it as an HDF5 dataset.

    The dataset is read with Minari's loader; each episode is rendered exactly from its per-step states when
    it has them, else by replaying its actions from its initial state.
    """

    source: Positional[str]
    """A Minari dataset id in the local Minari folder (such as `D4RL/door/human-v2`), or a dataset folder."""
    task: str
    """The task of the data (see `rrlfd envs`)."""
    out: Path
    """The HDF5 dataset to create (it must not exist)."""
    image_size: int | None = None
    """Camera resolution (default: the env's, 240 for UR5 and 128 for Adroit)."""
    camera: str | None = None
    """Camera name of an Adroit task (default: the task's)."""
    only_successful: bool = False
    """Keep only the episodes whose re-rendering succeeds (default: keep all)."""
    episodes: tuple[int, ...] = ()
    """Indices of the episodes to ingest (default: all)."""
    datasets_path: Path | None = None
    """The local Minari folder of dataset ids (default: `$MINARI_DATASETS_PATH` or `~/.minari/datasets`)."""
    progress: bool = True
    """Show a progress bar on stderr."""


def run(args: Args) -> dict[str, Any]:
    """Ingest the dataset and print the summary line."""
    from rrlfd.data.ingest_minari import MinariIngestConfig, ingest_minari

    config = MinariIngestConfig(
        source=args.source,
        task=args.task,
        out=args.out,
        image_size=args.image_size,
        camera=args.camera,
        only_successful=args.only_successful,
        episodes=args.episodes,
        datasets_path=args.datasets_path,
    )
    summary = ingest_minari(config, progress=args.progress).to_dict()
    print_json_line(summary)
    return summary
