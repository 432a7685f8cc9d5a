"""Exceptions a user can cause. The CLI prints them as one line on stderr and exits with code 2."""

import re
import sys
from collections.abc import Callable


class RrlfdError(Exception):
    """Base class of errors caused by user input (a bad flag, a missing file, a mismatched checkpoint)."""


class ConfigError(RrlfdError, ValueError):
    """An option has a value that is not allowed."""


class DataError(RrlfdError, ValueError):
    """A dataset or checkpoint file is missing, corrupt or does not match what was asked for."""


class UsageError(ConfigError):
    """The command line does not parse: an unknown or missing flag, a value of the wrong type."""


class MissingFileError(RrlfdError, FileNotFoundError):
    """A file the command needs does not exist."""


class TrainingError(RrlfdError, RuntimeError):
    """Training cannot go on (a learner's losses or gradients keep being NaN or inf)."""


def require(ok: bool, message: str) -> None:
    """Raise ``ConfigError(message)`` unless ``ok`` (the configs' field checks)."""
    if not ok:
        raise ConfigError(message)


def report_errors(action: Callable[[], object]) -> int:
    """Run a script's ``action``: 0, or 2 with an ``RrlfdError`` as one line on stderr (as the CLI does)."""
    try:
        action()
    except RrlfdError as err:
        print("error: " + " ".join(str(err).split()), file=sys.stderr)
        return 2
    return 0


_BOX = "│╭╮╰╯─"


def one_line(text: str) -> str:
    """A message printed in a box (tyro's errors) as one line: its text, without the frame or help pointer.

    Of an "Argument helptext" part only the flag is kept (``--episodes INT``), not its description.
    """
    body: list[str] = []
    flag_next = in_help = False
    for raw in text.splitlines():
        if raw.strip().startswith(("╭", "╰")):  # the title and the bottom edge
            continue
        line = raw.strip(_BOX + " ")
        if line.startswith("For full helptext"):
            break
        if line.startswith("Argument helptext"):
            flag_next = in_help = True
        elif line and (flag_next or not in_help):
            body.append(f"({line})" if flag_next else line)
            flag_next = False
        elif not line and raw.strip():  # a rule between parts
            in_help = False
    return re.sub(r"^Error parsing [\w.-]+: ", "", " ".join(body))
