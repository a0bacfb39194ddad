"""Files written whole or not at all: a reader, or a crash mid-write, never meets half of one.

`write_text(path, text)` and `open_text(path)` (a context manager for writers
such as `csv.writer`) write into a temporary file beside `path`, flush it to
disk (fsync) and rename it onto `path` (atomic on POSIX within one folder);
if the writing fails, the temporary file goes and `path` keeps what it had.
`replace_with(path, write)` does the same for a file a library writes itself
(`write(temporary_path)`).
"""

from __future__ import annotations

import contextlib
import os
import threading
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import TextIO


def _partial(path: Path) -> Path:
    """A temporary name beside `path`, unique per process and thread."""
    return path.with_name(f".{path.name}.{os.getpid()}.{threading.get_ident()}.partial")


def _commit(partial: Path, path: Path) -> None:
    os.replace(partial, path)
    with contextlib.suppress(OSError):  # the rename itself on disk (not every FS allows it)
        folder = os.open(path.parent, os.O_RDONLY)
        try:
            os.fsync(folder)
        finally:
            os.close(folder)


@contextlib.contextmanager
def open_text(path: Path | str, newline: str | None = None) -> Iterator[TextIO]:
    """A text handle (UTF-8) whose content becomes `path` when the block ends without an
    exception."""
    path = Path(path)
    partial = _partial(path)
    try:
        with partial.open("w", encoding="utf-8", newline=newline) as handle:
            yield handle
            handle.flush()
            os.fsync(handle.fileno())
        _commit(partial, path)
    finally:
        partial.unlink(missing_ok=True)


def write_text(path: Path | str, text: str) -> Path:
    """`path` holding `text` (UTF-8), written atomically."""
    with open_text(path) as handle:
        handle.write(text)
    return Path(path)


def replace_with(path: Path | str, write: Callable[[Path], object]) -> Path:
    """`path` as `write(temporary path)` makes it, renamed onto `path` once it is done."""
    path = Path(path)
    partial = _partial(path)
    try:
        write(partial)
        with partial.open("rb") as handle:
            os.fsync(handle.fileno())
        _commit(partial, path)
    finally:
        partial.unlink(missing_ok=True)
    return path
