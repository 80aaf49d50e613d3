"""Output files of the command line, written whole or not at all."""

from __future__ import annotations

import os
import tempfile
from collections.abc import Callable
from pathlib import Path


def write_atomically(path: Path, write: Callable[[Path], object]) -> None:
    """Call ``write`` with a temporary path in ``path``'s directory, then rename it to
    ``path``: a reader sees the old file or the whole new one, never a part; on any error the
    temporary file is removed and ``path`` is left as it was. The temporary file is
    ``.{name}.XXXX.tmp{suffix}`` (hidden, with ``path``'s suffix).

    Raises:
        OSError: the directory cannot be written, or the rename fails (``write``'s own
            errors pass through too).
    """
    fd, tmp = tempfile.mkstemp(
        prefix=f".{path.name}.", suffix=f".tmp{path.suffix}", dir=path.parent or "."
    )  # the path's own suffix last: writers that pick the format by it (a plot) still can
    os.close(fd)
    try:
        write(Path(tmp))
        os.chmod(tmp, 0o666 & ~umask())  # mkstemp's file is private; the output is not
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def umask() -> int:
    """The process's file-creation mask (read by setting it and putting it back)."""
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def one_line(message: object) -> str:
    """A message on one line (some libraries' errors span several).

    >>> one_line("bad value\\n  in line 3")
    'bad value in line 3'
    """
    return " ".join(str(message).split())
