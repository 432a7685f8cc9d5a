"""Generated tables written into hand-written files: each between a begin marker line and an end marker line.

``rrlfd results`` writes its tables into a README or a docs page this way (``--claims-into``,
``--methods-into``), so the numbers there are the archive's and a test can hold them to it.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

from rrlfd.errors import DataError
from rrlfd.utils import atomic_write


def splice_blocks(text: str, tables: Mapping[str, Sequence[str]], end: str) -> str | None:
    """``text`` with each block from a begin marker (a key of ``tables``) to the next ``end`` replaced.

    The block's old lines give way to that marker's table; everything outside the blocks stays as it was.
    ``None`` where ``text`` has no block, or a marker without its pair.
    """
    out: list[str] = []
    table: Sequence[str] | None = None  # the open block's table
    blocks = 0
    for line in text.splitlines():
        mark = line.strip()
        if table is None and mark in tables:
            table, blocks = tables[mark], blocks + 1
        elif table is not None and mark == end:
            out += table
            table = None
        elif mark in tables or mark == end:
            return None  # a begin inside a block, or an end outside one
        elif table is not None:
            continue  # the block's old table
        out.append(line)
    if table is not None or blocks == 0:
        return None
    return "\n".join(out) + ("\n" if text.endswith("\n") else "")


def splice_or_refuse(text: str, tables: Mapping[str, Sequence[str]], end: str, source: str, what: str) -> str:
    """``splice_blocks``, refusing a text without a well-formed block of ``what``.

    Raises:
        DataError: no block, or a marker without its pair (``source`` names the file).
    """
    spliced = splice_blocks(text, tables, end)
    if spliced is None:
        starts = " or ".join(f"`{begin}`" for begin in tables)
        raise DataError(
            f"{source} needs a block of {what}: a line {starts}, then `{end}`; add them where it goes, run "
            "again."
        )
    return spliced


def marked_file(path: Path, flag: str, begins: Sequence[str], end: str, what: str) -> str:
    """The text of a file to write ``what`` into, checked for its markers (before any work is done).

    Raises:
        DataError: no such file, or no block of ``begins`` … ``end`` in it.
    """
    if not path.is_file():
        raise DataError(f"{flag} {path}: no such file; name a file that holds the markers of {what}.")
    text = path.read_text()
    splice_or_refuse(text, dict.fromkeys(begins, ()), end, f"{flag} {path}", what)
    return text


def write_blocks(
    paths: Sequence[Path], flag: str, tables: Mapping[str, Sequence[str]], end: str, what: str
) -> None:
    """Write ``tables`` between the markers of each of ``paths``, each file atomically."""
    for path in paths:
        text = marked_file(path, flag, list(tables), end, what)
        spliced = splice_or_refuse(text, tables, end, f"{flag} {path}", what)
        atomic_write(path, lambda tmp, text=spliced: tmp.write_text(text))
