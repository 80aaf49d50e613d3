"""Reading an import's text file: errors name the file and, for a byte that is not UTF-8, the
line it is on."""

from __future__ import annotations

from pathlib import Path


def read_text(path: Path, what: str, error: type[ValueError], encoding: str = "utf-8") -> str:
    """The text of ``path`` (a map yaml, a goals CSV).

    Args:
        path: The file.
        what: What the file is, for messages ("goals file").
        error: The exception raised on failure (the importer's own).
        encoding: ``utf-8``, or ``utf-8-sig`` to drop a byte-order mark.

    Raises:
        error: ``FILE: cannot read WHAT: reason`` when the file cannot be read,
            ``FILE:LINE: WHAT is not UTF-8 text (byte 0x.. at offset N)`` when it is not text.
    """
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise error(f"{path}: cannot read {what}: {exc.strerror or exc}") from None
    try:
        return data.decode(encoding)
    except UnicodeDecodeError as exc:
        start = exc.start + (
            3 if encoding == "utf-8-sig" and data.startswith(b"\xef\xbb\xbf") else 0
        )
        line = data.count(b"\n", 0, start) + 1
        raise error(
            f"{path}:{line}: {what} is not UTF-8 text (byte 0x{data[start]:02x} at offset {start})"
        ) from None
