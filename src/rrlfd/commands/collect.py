"""``rrlfd collect``: record successful expert demonstrations into an HDF5 dataset."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from rrlfd.commands._dataset_cli import config_from, run_and_report
from rrlfd.data.collect import CollectConfig, CollectOptions, collect_demos


@dataclass(frozen=True)
class Args(CollectOptions):
    """Roll out the task's expert, keep only successful episodes and write them to an HDF5 dataset.

    UR5 tasks use their scripted expert (each demo recorded from `--viewpoints` cameras); Adroit tasks need a
    state-based expert policy (`--expert`). Seeds `--seed`, `--seed`+1, ... are tried until `--episodes`
    successes; failed seeds are skipped and counted.
    """

    progress: bool = True
    """Show a progress bar on stderr."""


def run(args: Args) -> dict[str, Any]:
    """Collect the demos and print the summary line."""
    return run_and_report(collect_demos, config_from(args, CollectConfig), progress=args.progress)
