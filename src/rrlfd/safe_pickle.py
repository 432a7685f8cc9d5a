"""Unpickling files that may name only known globals, with one-line errors.

A leaf (standard library only) so that the experts' DAPG loader and the data layer's hand_dapg ingester
share it without importing each other.
"""

from __future__ import annotations

import pickle
from pathlib import Path
from typing import Any, ClassVar

from rrlfd.errors import DataError, MissingFileError

_UNREADABLE = (pickle.UnpicklingError, EOFError, AttributeError, TypeError, ValueError)
"""What unpickling a file that is not a readable pickle raises."""


class SafeUnpickler(pickle.Unpickler):
    """A ``pickle.Unpickler`` of files that may name only known globals, with one-line errors (``load_file``).

    A subclass's ``find_class`` refuses every other global with a ``DataError`` (so ``load()`` raises it), and
    its class attributes describe its files.
    """

    kind: ClassVar[str] = "restricted"
    """What the files hold, for the message of an unreadable one (``DAPG policy``)."""
    missing: ClassVar[str] = "no file at {path}; check the path."
    """The message when there is no file (``{path}`` is replaced by the path)."""
    read_errors: ClassVar[tuple[type[Exception], ...]] = ()
    """Exception types that mean an unreadable file, besides the usual ones of ``pickle``."""

    @classmethod
    def load_file(cls, path: Path) -> Any:
        """Unpickle the file ``path``.

        Raises:
            MissingFileError: there is no file at ``path``.
            DataError: the file names a refused global, or it is not a readable pickle.
        """
        if not path.is_file():
            raise MissingFileError(cls.missing.format(path=path))
        try:
            with path.open("rb") as file:
                return cls(file).load()
        except DataError as err:
            raise DataError(f"{path}: {err}") from None
        except (*_UNREADABLE, *cls.read_errors) as err:
            raise DataError(
                f"{path} is not a readable {cls.kind} pickle ({type(err).__name__}: {err})."
            ) from err
