"""Exceptions a user can cause. The CLI prints them as one line on stderr and exits with code 2."""


class RrlfdError(Exception):
    """Base class of errors caused by user input (a bad flag, a missing file, a mismatched checkpoint)."""


class ConfigError(RrlfdError, ValueError):
    """An option has a value that is not allowed."""


class DataError(RrlfdError, ValueError):
    """A dataset or checkpoint file is missing, corrupt or does not match what was asked for."""


class MissingFileError(RrlfdError, FileNotFoundError):
    """A file the command needs does not exist."""


def require(ok: bool, message: str) -> None:
    """Raise ``ConfigError(message)`` unless ``ok`` (the configs' field checks)."""
    if not ok:
        raise ConfigError(message)
