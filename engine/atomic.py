"""The one way this project writes a file: to a temporary sibling, then renamed into place.

A killed writer leaves the old file or the new one, never a half-written one; the temporary
name is ``.<stem>.tmp<pid><suffix>`` in the same folder (so the rename is atomic and tools
that pick files by suffix still recognise it), and it is removed when the write fails.
"""

from __future__ import annotations

import os
from contextlib import contextmanager
from pathlib import Path


def atomic_path(path) -> Path:
    """A temporary sibling of ``path`` (same folder, same suffix) to write and then rename."""
    path = Path(path)
    return path.with_name(f".{path.stem}.tmp{os.getpid()}{path.suffix}")


@contextmanager
def atomic_target(path):
    """``with atomic_target(p) as tmp:`` write ``tmp`` (a path) any way you like; it replaces
    ``p`` when the block succeeds and is removed when it fails."""
    path = Path(path)
    tmp = atomic_path(path)
    try:
        yield tmp
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()


def atomic_write_bytes(path, data: bytes) -> None:
    with atomic_target(path) as tmp:
        tmp.write_bytes(data)


def atomic_write_text(path, text: str) -> None:
    with atomic_target(path) as tmp:
        tmp.write_text(text)
