"""``rrlfd ingest hand-dapg``: replay the hand_dapg human demos of an Adroit task and store them rendered."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

from tyro.conf import Positional

from rrlfd.utils import print_json_line


@dataclass(frozen=True)
class Args:
    """Replay the hand_dapg human demos of an Adroit task and store them rendered.

    Each demo is replayed from its initial state (all recorded actions, open loop); the replayed observations,
    rendered frames and sim states are stored, with the recorded and the replayed success.
    """

    source: Positional[Path]
    """The hand_dapg `{task}-v0_demos.pickle` file."""
    task: str
    """The Adroit task of the demos (door, hammer, pen, relocate)."""
    out: Path
    """The HDF5 dataset to create (it must not exist)."""
    image_size: int | None = None
    """Camera resolution (default: the env's, 128)."""
    camera: str | None = None
    """Camera name (default: the task's, `vil_camera`; Pen `fixed`)."""
    only_successful: bool = False
    """Keep only the demos whose replay succeeds by DAPG's rule (default: keep all, as the paper's BC did)."""
    demos: tuple[int, ...] = ()
    """Indices of the demos to ingest (default: all)."""
    progress: bool = True
    """Show a progress bar on stderr."""


def run(args: Args) -> dict[str, Any]:
    """Ingest the demos and print the summary line."""
    from rrlfd.data.ingest import HandDapgIngestConfig, ingest_hand_dapg

    config = HandDapgIngestConfig(
        source=args.source,
        task=args.task,
        out=args.out,
        image_size=args.image_size,
        camera=args.camera,
        only_successful=args.only_successful,
        demos=args.demos,
    )
    summary = ingest_hand_dapg(config, progress=args.progress).to_dict()
    print_json_line(summary)
    return summary
