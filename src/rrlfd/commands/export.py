"""``rrlfd export``: export an HDF5 dataset to another format (Minari)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

from tyro.conf import Positional

from rrlfd.commands._dataset_cli import config_from, run_and_report


@dataclass(frozen=True)
class Args:
    """Export an rrlfd HDF5 dataset to a Minari dataset in the local Minari folder.

    Frames are stored uncompressed, with the per-step simulator states, so that `rrlfd ingest minari` reads
    the export back exactly.
    """

    source: Positional[Path]
    """The rrlfd HDF5 dataset."""
    out: str
    """The Minari dataset id to create, `(namespace/)name-v(version)`, for example `rrlfd/door/human-v0`."""
    format: Literal["minari"] = "minari"
    """Export format (only Minari: LeRobot's format needs pyarrow and a video encoder, not installed)."""
    datasets_path: Path | None = None
    """The local Minari folder to write to (default: `$MINARI_DATASETS_PATH` or `~/.minari/datasets`)."""
    episodes: tuple[int, ...] = ()
    """Indices of the episodes to export (default: all)."""
    author: str | None = None
    """Author recorded in the Minari metadata."""
    description: str | None = None
    """Description recorded in the Minari metadata (default: task, expert and source file)."""
    progress: bool = True
    """Show a progress bar on stderr."""


def run(args: Args) -> dict[str, Any]:
    """Export the dataset and print the summary line."""
    from rrlfd.data.export import MinariExportConfig, export_minari

    config = config_from(args, MinariExportConfig, dataset_id=args.out)
    return run_and_report(export_minari, config, progress=args.progress)
