"""Atomic file output: write beside the target, rename onto it only on success."""

from __future__ import annotations

import os
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

__all__ = ["atomic_output"]


@contextmanager
def atomic_output(path: str | os.PathLike[str], suffix: str = ".partial") -> Iterator[Path]:
    """Yield a temporary path next to ``path``; rename it onto ``path`` when the block succeeds.

    The parent folder is created. On any exception the temporary file is
    removed and ``path`` is left as it was. The result is mode 0644
    (``mkstemp`` would leave 0600). ``suffix`` is the temporary file's
    suffix, for writers that pick a format from it (e.g. ``.png``).
    Callers check for an existing ``path`` (and ``--overwrite``) first.
    """
    target = Path(path)
    target.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=target.name + ".", suffix=suffix, dir=target.parent)
    os.close(fd)
    try:
        yield Path(tmp)
        os.chmod(tmp, 0o644)
        os.replace(tmp, target)
    finally:
        Path(tmp).unlink(missing_ok=True)
