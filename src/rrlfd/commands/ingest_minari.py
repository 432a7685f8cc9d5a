"""``rrlfd ingest minari``: re-render a Minari dataset already on disk in our env and store it as HDF5."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from tyro.conf import Positional

from rrlfd.commands._dataset_cli import config_from, run_and_report
from rrlfd.data.ingest_minari import MinariIngestConfig, MinariIngestOptions, ingest_minari


@dataclass(frozen=True)
class Args(MinariIngestOptions):
    """Re-render a local Minari dataset in the task's env and store it as an HDF5 dataset.

    The dataset is read with Minari's loader; each episode is rendered exactly from its per-step states when
    it has them, else by replaying its actions from its initial state.
    """

    source: Positional[str]
    progress: bool = True
    """Show a progress bar on stderr."""


def run(args: Args) -> dict[str, Any]:
    """Ingest the dataset and print the summary line."""
    return run_and_report(ingest_minari, config_from(args, MinariIngestConfig), progress=args.progress)
