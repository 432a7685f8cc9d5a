"""Small helpers shared by every layer: seeding, JSON output, shape checks."""

from __future__ import annotations

import contextlib
import json
import os
import random
import signal
import sys
import threading
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import numpy as np


def seed_everything(seed: int, deterministic: bool = False) -> None:
    """Seed Python, NumPy and torch (and make cuDNN deterministic if asked).

    Args:
        seed: the seed.
        deterministic: also ask torch for deterministic kernels (slower).
    """
    import torch

    os.environ.setdefault("PYTHONHASHSEED", str(seed))
    random.seed(seed)
    np.random.seed(seed)
    torch.manual_seed(seed)
    if deterministic:
        torch.backends.cudnn.deterministic = True
        torch.backends.cudnn.benchmark = False


def check_shape(array: Any, expected: tuple[int | None, ...], name: str) -> None:
    """Raise ``ValueError`` unless ``array.shape`` matches ``expected`` (``None`` matches any size).

    Args:
        array: a NumPy array or torch tensor.
        expected: the expected shape; ``None`` entries are wildcards.
        name: what the array is, for the message.
    """
    shape = tuple(array.shape)
    if len(shape) != len(expected) or any(
        e is not None and e != s for e, s in zip(expected, shape, strict=False)
    ):
        want = "[" + ", ".join("*" if e is None else str(e) for e in expected) + "]"
        raise ValueError(f"{name}: expected shape {want}, got {list(shape)}.")


def to_jsonable(value: Any) -> Any:
    """Turn NumPy scalars/arrays, paths and tuples into plain JSON types."""
    if isinstance(value, dict):
        return {str(k): to_jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [to_jsonable(v) for v in value]
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, Path):
        return str(value)
    return value


def print_json_line(summary: dict[str, Any], path: Path | None = None) -> None:
    """Print ``summary`` as one line of JSON on stdout (and write it to ``path`` if given).

    Every CLI command ends with this line so that scripts can read its key figures.
    """
    data = to_jsonable(summary)
    if path is not None:
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps(data, indent=2) + "\n")
    sys.stdout.write(json.dumps(data) + "\n")
    sys.stdout.flush()


def previous_path(path: Path) -> Path:
    """Where ``atomic_write(..., keep_previous=True)`` keeps the file it replaced (``NAME.prev.SUFFIX``)."""
    return path.with_name(f"{path.stem}.prev{path.suffix}")


def remove_stale_temporaries(path: Path) -> None:
    """Delete the temporaries of ``path`` that killed writers left (their process is gone)."""
    for tmp in path.parent.glob(f".{path.name}.tmp-*"):
        pid = tmp.name.rsplit("-", 1)[-1]
        if pid.isdigit() and int(pid) != os.getpid() and not _alive(int(pid)):
            tmp.unlink(missing_ok=True)


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # another user's process
        return True
    return True


def atomic_write(path: Path, write: Callable[[Path], Any], keep_previous: bool = False) -> Path:
    """Write ``path`` through ``write(tmp)``, fsync and rename: a crash leaves the old file or the new one.

    Args:
        path: the file to (re)write.
        write: writes the content to the temporary path it is given (same folder, so the rename is atomic).
        keep_previous: keep the replaced file as ``previous_path(path)`` (a hard link, so ``path`` is whole at
            every moment), for a reader that finds the new one damaged.

    Returns:
        ``path``.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    remove_stale_temporaries(path)
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    try:
        write(tmp)
        with tmp.open("rb+") as f:
            os.fsync(f.fileno())
        if keep_previous and path.exists():
            previous_path(path).unlink(missing_ok=True)
            os.link(path, previous_path(path))
        os.replace(tmp, path)
        directory = os.open(path.parent, os.O_RDONLY)
        try:
            os.fsync(directory)  # the rename itself survives a power loss
        finally:
            os.close(directory)
    finally:
        tmp.unlink(missing_ok=True)
    return path


class StopRequest:
    """Set when the user asked the process to stop (Ctrl-C or SIGTERM), for a loop to stop at a safe point."""

    requested: bool = False


@contextlib.contextmanager
def stop_at_a_safe_point() -> Iterator[StopRequest]:
    """Turn the first Ctrl-C or SIGTERM into a request that the caller's loop honours between steps.

    The loop saves its state and stops; a second signal interrupts at once (the previous handlers are back).
    Outside the main thread, where signals cannot be caught, nothing changes.
    """
    stop = StopRequest()
    if threading.current_thread() is not threading.main_thread():
        yield stop
        return
    previous = {sig: signal.getsignal(sig) for sig in (signal.SIGINT, signal.SIGTERM)}

    def request(signum: int, frame: Any) -> None:
        stop.requested = True
        for sig, handler in previous.items():
            signal.signal(sig, handler)

    for sig in previous:
        signal.signal(sig, request)
    try:
        yield stop
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
