"""The ``rrlfd`` command: a thin dispatcher from subcommand names to the modules in ``rrlfd.commands``.

Each command module defines a frozen dataclass ``Args`` (tyro turns its fields and docstrings into flags and
``--help``) and ``run(args) -> dict``; the dict is the command's summary, already printed as its last line of
JSON. Modules are imported only when their command runs, so ``rrlfd --help`` is instant.

A module that also defines ``default_args(preset, config)`` and ``DEFAULT_PRESET`` gets presets and run
configs: ``--preset NAME`` or ``--config RUN/config.yaml`` picks the ``Args`` whose values are the defaults,
and explicit flags override them (``tyro.cli(..., default=...)``). ``--help`` shows the chosen defaults. A
module's ``ALIASES`` (short flag -> full flag) are rewritten before parsing.
"""

from __future__ import annotations

import contextlib
import importlib
import io
import os
import signal
import sys
import typing
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from rrlfd.errors import RrlfdError, UsageError, one_line

# name -> module in rrlfd.commands (nested dicts are command groups: `rrlfd ingest hand-dapg ...`).
COMMANDS: dict[str, str | dict[str, str]] = {
    "envs": "envs",
    "rollout": "rollout",
    "collect": "collect",
    "ingest": {"hand-dapg": "ingest_hand_dapg", "minari": "ingest_minari"},
    "export": "export",
    "train-bc": "train_bc",
    "eval": "evaluate",
    "train-residual": "train_residual",
    "train-rl": "train_rl",
    "quickstart": "quickstart",
    "sweep": "sweep",
    "results": "results",
    "archive": "archive",
}

_SUMMARIES = {
    "envs": "list the tasks with their observation and action spaces",
    "rollout": "run a policy (an expert, a BC or residual run) for some episodes and report success",
    "collect": "record expert demonstrations into an HDF5 dataset",
    "ingest": "convert existing demonstrations (hand_dapg pickles, Minari datasets) into an HDF5 dataset",
    "export": "export an HDF5 dataset to another format (Minari)",
    "train-bc": "train the BC base policy on a dataset",
    "eval": "evaluate a BC or residual run on the fixed held-out initial states",
    "train-residual": "train a residual policy with DMPO on a frozen base (a BC run, a script, any base)",
    "train-rl": "train the residual or a baseline (fine-tuning BC, RL from scratch) with the same learner",
    "quickstart": "run the whole pipeline (demos, BC, residual, report) at small scale",
    "sweep": "run a grid of tasks x methods x seeds from a spec file, resumably, into one results table",
    "results": "aggregate a results table over seeds (rliable) into results.md and an HTML page with plots",
    "archive": "copy a sweep's records (tables, configs, evaluations; no weights) into an archive to commit",
}


def _usage(group: str | None = None) -> str:
    if group is None:
        lines = ["usage: rrlfd COMMAND [--help] [ARGS...]", "", "commands:"]
        lines += [f"  {name:<16}{_SUMMARIES[name]}" for name in COMMANDS]
    else:
        sub = COMMANDS[group]
        assert isinstance(sub, dict)
        lines = [f"usage: rrlfd {group} SOURCE [--help] [ARGS...]", "", "sources:"]
        lines += [f"  {name}" for name in sub]
    return "\n".join(lines)


def _flag_value(argv: Sequence[str], flag: str) -> str | None:
    """The value of the last ``FLAG VALUE`` or ``FLAG=VALUE`` in ``argv`` (``None`` if absent)."""
    value = None
    for index, arg in enumerate(argv):
        if arg == flag and index + 1 < len(argv):
            value = argv[index + 1]
        elif arg.startswith(flag + "="):
            value = arg.split("=", 1)[1]
    return value


def _expand_aliases(argv: Sequence[str], aliases: dict[str, str]) -> list[str]:
    """Rewrite the short flags (``--frames 5`` or ``--frames=5``) to the full ones."""
    out = []
    for arg in argv:
        flag, sep, value = arg.partition("=")
        out.append(aliases[flag] + sep + value if flag in aliases else arg)
    return out


def _parse(module: Any, argv: list[str], prog: str) -> Any:
    """Build the command's ``Args`` from ``argv``, over its preset's or run config's defaults.

    Raises:
        UsageError: the arguments do not parse (tyro's boxed message, as one line).
    """
    import tyro

    argv = _expand_aliases(argv, getattr(module, "ALIASES", {}))
    default_args = getattr(module, "default_args", None)
    kwargs: dict[str, Any] = {"args": argv, "prog": prog}
    if default_args is not None:
        preset = _flag_value(argv, "--preset") or module.DEFAULT_PRESET
        config = _flag_value(argv, "--config")
        # An unknown preset falls back to the default one; tyro then rejects the `--preset` value.
        presets = typing.get_args(module.PresetName)
        # A module's PREPARSED flags (`--method`) pick defaults too: `default_args(..., method=VALUE)`.
        early = {f.lstrip("-"): _flag_value(argv, f) for f in getattr(module, "PREPARSED", ())}
        kwargs["default"] = default_args(
            preset if preset in presets else module.DEFAULT_PRESET, config and Path(config), **early
        )
    printed = io.StringIO()
    try:
        with contextlib.redirect_stderr(printed):
            return tyro.cli(module.Args, **kwargs)
    except SystemExit as stop:
        if stop.code in (0, None):  # --help went to stdout; anything else tyro said goes out as it was
            sys.stderr.write(printed.getvalue())
            raise
        raise UsageError(f"{one_line(printed.getvalue())} (see `{prog} --help`)") from None


def _interrupt(signum: int, frame: Any) -> None:
    raise KeyboardInterrupt


def main(argv: Sequence[str] | None = None) -> int:
    """Parse ``argv`` (default: ``sys.argv[1:]``), run the command and return the exit code."""
    argv = list(sys.argv[1:] if argv is None else argv)
    if not argv or argv[0] in ("-h", "--help"):
        print(_usage())
        return 0
    name, rest = argv[0], argv[1:]
    if name not in COMMANDS:
        print(f"error: unknown command {name!r}; `rrlfd --help` lists the commands.", file=sys.stderr)
        return 2
    target = COMMANDS[name]
    prog = f"rrlfd {name}"
    if isinstance(target, dict):
        if not rest or rest[0] in ("-h", "--help"):
            print(_usage(name))
            return 0
        if rest[0] not in target:
            print(f"error: unknown source {rest[0]!r}; `rrlfd {name} --help` lists them.", file=sys.stderr)
            return 2
        prog, module_name, rest = f"{prog} {rest[0]}", target[rest[0]], rest[1:]
    else:
        module_name = target
    os.environ.setdefault("MUJOCO_GL", "egl")
    signal.signal(signal.SIGTERM, _interrupt)  # `kill` stops a command as Ctrl-C does
    try:
        module = importlib.import_module(f"rrlfd.commands.{module_name}")
        args = _parse(module, rest, prog)
        if isinstance(getattr(args, "out", None), Path):
            from rrlfd.runs import check_writable

            check_writable(args.out)
        module.run(args)
    except RrlfdError as err:
        print("error: " + " ".join(str(err).split()), file=sys.stderr)  # one line, whatever the message holds
        return 2
    except KeyboardInterrupt:
        print("interrupted.", file=sys.stderr)
        return 130
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
