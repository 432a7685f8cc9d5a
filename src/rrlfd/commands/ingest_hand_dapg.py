"""``rrlfd ingest hand-dapg``: replay the hand_dapg human demos of an Adroit task and store them rendered."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

from tyro.conf import Positional

from rrlfd.commands._dataset_cli import config_from, run_and_report
from rrlfd.data.ingest import HandDapgIngestConfig, HandDapgIngestOptions, ingest_hand_dapg


@dataclass(frozen=True)
class Args(HandDapgIngestOptions):
    """Replay the hand_dapg human demos of an Adroit task and store them rendered.

    Each demo is replayed from its initial state (all recorded actions, open loop); the replayed observations,
    rendered frames and sim states are stored, with the recorded and the replayed success.
    """

    source: Positional[Path]
    progress: bool = True
    """Show a progress bar on stderr."""


def run(args: Args) -> dict[str, Any]:
    """Ingest the demos and print the summary line."""
    return run_and_report(ingest_hand_dapg, config_from(args, HandDapgIngestConfig), progress=args.progress)
