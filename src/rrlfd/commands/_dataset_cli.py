"""What the dataset commands (``collect``, ``ingest ...``, ``export``) share.

Their ``Args`` extend the library's options classes (``CollectOptions``, ...), whose docstrings give the help
of the flags; ``run`` builds the checked config from them, calls the library and prints the summary line.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import Any, Protocol, TypeVar

from rrlfd.utils import print_json_line

_Config = TypeVar("_Config")


class _Summary(Protocol):
    def to_dict(self) -> dict[str, Any]: ...


def config_from(args: Any, config_type: type[_Config], **values: Any) -> _Config:
    """Build the dataclass ``config_type`` from ``values`` and, for its other fields, those of ``args``."""
    names = [field.name for field in dataclasses.fields(config_type) if field.name not in values]
    return config_type(**{name: getattr(args, name) for name in names}, **values)


def run_and_report(operation: Callable[..., _Summary], config: Any, *, progress: bool) -> dict[str, Any]:
    """Run ``operation(config, progress=progress)`` and print its summary as the command's JSON line.

    Returns:
        The summary, as printed.
    """
    summary = operation(config, progress=progress).to_dict()
    print_json_line(summary)
    return summary
