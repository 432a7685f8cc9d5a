"""Run directories: the files every training run writes, and the check that an existing one is the same run.

A run directory ``runs/<name>/`` holds (DESIGN.md "Run directories"):

- ``config.yaml``: the resolved config and what identifies the run (task, data), enough to reproduce it;
- ``run.json``: ``{"kind", "task", "env"}``, what ``rrlfd eval --policy RUN`` needs (``rrlfd.policies``);
- ``summary.json``: the final JSON line of the command;
- ``metrics.csv`` and ``tb/`` (TensorBoard events): the same namespaced metrics (``rrlfd.metrics``);
- ``checkpoints/NAME.safetensors`` + ``NAME.json``: weights and their description (``rrlfd.checkpoint``);
- ``train_state.pt``: optimizer, RNG and counters for resuming; ``split.json``: the train/validation split.

Every JSON and YAML file is written atomically (temporary name, fsync, rename: ``utils.atomic_write``).
"""

from __future__ import annotations

import json
from collections.abc import Collection, Mapping
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any

import yaml

from rrlfd.errors import ConfigError, DataError
from rrlfd.utils import atomic_write, remove_stale_temporaries, to_jsonable

CONFIG_FILE = "config.yaml"
RUN_FILE = "run.json"
"""What ``rrlfd.policies.read_run_info`` reads."""
SUMMARY_FILE = "summary.json"
SPLIT_FILE = "split.json"
METRICS_FILE = "metrics.csv"
TRAIN_STATE_FILE = "train_state.pt"
CHECKPOINT_DIR = "checkpoints"
TENSORBOARD_DIR = "tb"
_MAX_DIFFS_SHOWN = 3


@dataclass(frozen=True)
class RunDir:
    """The paths of one run directory (nothing is created until a file is written).

    Args:
        path: the directory, e.g. ``runs/pick_bc``.
    """

    path: Path

    @property
    def config(self) -> Path:
        """``config.yaml``."""
        return self.path / CONFIG_FILE

    @property
    def run_info(self) -> Path:
        """``run.json``."""
        return self.path / RUN_FILE

    @property
    def summary(self) -> Path:
        """``summary.json``."""
        return self.path / SUMMARY_FILE

    @property
    def split(self) -> Path:
        """``split.json``."""
        return self.path / SPLIT_FILE

    @property
    def metrics(self) -> Path:
        """``metrics.csv``."""
        return self.path / METRICS_FILE

    @property
    def train_state(self) -> Path:
        """``train_state.pt``."""
        return self.path / TRAIN_STATE_FILE

    @property
    def tensorboard(self) -> Path:
        """``tb/``, the TensorBoard event directory."""
        return self.path / TENSORBOARD_DIR

    def checkpoint(self, name: str) -> Path:
        """The stem (no suffix) of checkpoint ``name`` (``best``, ``last``)."""
        return self.path / CHECKPOINT_DIR / name

    def is_empty(self) -> bool:
        """Whether the directory does not exist or holds nothing."""
        return not self.path.exists() or not any(self.path.iterdir())


def _atomic_write_text(path: Path, text: str) -> Path:
    return atomic_write(path, lambda tmp: tmp.write_text(text))


def write_json(path: Path, data: Mapping[str, Any]) -> Path:
    """Write ``data`` as indented JSON, atomically."""
    return _atomic_write_text(path, json.dumps(to_jsonable(dict(data)), indent=2) + "\n")


def read_json(path: Path) -> dict[str, Any]:
    """Read a JSON file of a run.

    Raises:
        DataError: if the file is not valid JSON.
    """
    try:
        return json.loads(path.read_text())
    except json.JSONDecodeError as err:
        raise DataError(f"{path} is not valid JSON ({err}); the run directory is damaged.") from err


def write_yaml(path: Path, data: Mapping[str, Any]) -> Path:
    """Write ``data`` as YAML (keys in insertion order), atomically."""
    return _atomic_write_text(path, yaml.safe_dump(to_jsonable(dict(data)), sort_keys=False))


def read_yaml(path: Path) -> dict[str, Any]:
    """Read a YAML file of a run.

    Raises:
        DataError: if the file is not valid YAML or not a mapping.
    """
    try:
        data = yaml.safe_load(path.read_text())
    except yaml.YAMLError as err:
        raise DataError(f"{path} is not valid YAML ({err}); the run directory is damaged.") from err
    if not isinstance(data, dict):
        raise DataError(f"{path} does not hold a mapping; the run directory is damaged.")
    return data


def config_from_dict(cls: type[Any], data: Mapping[str, Any], source: Path) -> Any:
    """Rebuild a flat config dataclass from its ``asdict`` in a run's ``config.yaml`` (lists become tuples).

    Raises:
        DataError: ``data`` names a setting ``cls`` does not have.
    """
    names = {f.name for f in fields(cls)}
    unknown = sorted(set(data) - names)
    if unknown:
        raise DataError(
            f"{source}: {cls.__name__} has no setting {', '.join(unknown)}; the file is from another version "
            "of rrlfd or was edited by hand."
        )
    return cls(**{key: tuple(value) if isinstance(value, list) else value for key, value in data.items()})


def write_run_info(run: RunDir, kind: str, task: str, env: Mapping[str, Any]) -> Path:
    """Write ``run.json``: the run's kind, task and the ``make_env`` keyword arguments its policy needs."""
    return write_json(run.run_info, {"kind": kind, "task": task, "env": dict(env)})


def _flatten(data: Any, prefix: str = "") -> dict[str, Any]:
    if isinstance(data, dict):
        out: dict[str, Any] = {}
        for key, value in data.items():
            out.update(_flatten(value, f"{prefix}{key}."))
        return out
    return {prefix.rstrip("."): data}


def describe_differences(stored: Mapping[str, Any], current: Mapping[str, Any]) -> list[str]:
    """List the differing leaves of two nested dicts as ``key: stored -> current`` (sorted by key)."""
    old, new = _flatten(to_jsonable(dict(stored))), _flatten(to_jsonable(dict(current)))
    missing = object()
    keys = sorted(set(old) | set(new))
    return [
        f"{key}: {old.get(key, '(absent)')!r} -> {new.get(key, '(absent)')!r}"
        for key in keys
        if old.get(key, missing) != new.get(key, missing)
    ]


MIN_FREE_BYTES = 256 * 2**20
"""A command refuses to start writing with less free disk than this (a checkpoint or a dataset chunk)."""


def check_writable(path: Path, min_free: int = MIN_FREE_BYTES) -> None:
    """Refuse an output path this process cannot write, or on a disk that is (almost) full, before any work.

    Raises:
        ConfigError: the nearest existing folder of ``path`` is read-only, not a folder, or its disk has less
            than ``min_free`` bytes free.
    """
    import shutil
    import tempfile

    path = Path(path).absolute()
    folder = path.parent if path.is_file() else path  # an existing output file: the command decides about it
    while not folder.exists():
        folder = folder.parent
    if not folder.is_dir():
        raise ConfigError(f"cannot write {path}: {folder} is a file, not a folder; pass another `--out`.")
    try:
        with tempfile.TemporaryFile(dir=folder):
            pass
    except OSError as err:
        raise ConfigError(
            f"cannot write {path}: {folder} is not writable ({err.strerror}); pass another `--out`."
        ) from err
    free = shutil.disk_usage(folder).free
    if free < min_free:
        raise ConfigError(
            f"only {free / 2**20:.0f} MiB free on the disk of {path}; free space or pass another `--out`."
        )


_OFF = (False, 0, None)
"""Values that mean "this option is off" (a count of 0 included), for options older runs did not store."""


def check_same_run(
    run: RunDir,
    identity: Mapping[str, Any],
    ignore: Collection[str] = (),
    defaults: Mapping[str, Any] | None = None,
) -> bool:
    """Check whether ``run`` is new or already holds the run described by ``identity``.

    Args:
        run: the run directory (``--out``).
        identity: what makes a run itself (kind, task, data, resolved config), as written to ``config.yaml``;
            other keys of the stored file are not compared.
        ignore: dotted keys (``"residual.eval_workers"``) that may differ: settings of how a run goes, not of
            what it computes.
        defaults: the identity's default values (same nesting): an option an older run did not store matches
            when it is at its default, which is what that run did.

    Returns:
        ``False`` if the directory is new (absent, empty, or holding only the temporary of a first
        ``config.yaml`` that a killed process never renamed), ``True`` if it holds this run.

    Raises:
        ConfigError: if the directory holds something else: files but no ``config.yaml``, or a run with a
            different identity (the message lists the first differences).
    """
    if not run.config.is_file():
        remove_stale_temporaries(run.config)  # a kill during the first config write leaves only that
        if run.is_empty():
            return False
        raise ConfigError(
            f"{run.path} exists and is not an rrlfd run (no {CONFIG_FILE}); pass a new `--out` instead of "
            "overwriting it."
        )
    stored = read_yaml(run.config)
    current = to_jsonable(dict(identity))
    stored_identity = {key: stored.get(key) for key in current}
    # Round-trip through YAML so that tuples, floats and paths compare as they are stored.
    current = yaml.safe_load(yaml.safe_dump(current, sort_keys=False))
    old, new = _flatten(to_jsonable(stored_identity)), _flatten(current)
    # An option added to the config after the run was written, and off now (False, 0 or None) or at its
    # default, is what that older run did.
    flat_defaults = _flatten(yaml.safe_load(yaml.safe_dump(to_jsonable(dict(defaults or {})))))
    old = {key: value for key, value in old.items() if key not in ignore}
    new = {
        key: value
        for key, value in new.items()
        if key not in ignore
        and (key in old or (value not in _OFF and (key not in flat_defaults or value != flat_defaults[key])))
    }
    diffs = describe_differences(old, new)
    if diffs:
        shown = "; ".join(diffs[:_MAX_DIFFS_SHOWN]) + ("; ..." if len(diffs) > _MAX_DIFFS_SHOWN else "")
        raise ConfigError(
            f"{run.path} holds a different run ({shown}); pass a new `--out`, or the stored settings to "
            "resume or report it."
        )
    return True
