"""Atomic writes: a file is written beside its target, flushed, then renamed over it, so a reader
(or a crash) sees the old file or the new one, never half of one."""

from __future__ import annotations

import contextlib
import errno
import json
import os
import tempfile
from pathlib import Path
from typing import IO, Iterator


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


# mkstemp makes owner-only files; a written file gets the mode a plain open() would give.
_FILE_MODE = 0o666 & ~_umask()


@contextlib.contextmanager
def atomic_file(path: Path, mode: str = "wb") -> Iterator[IO]:
    """A file to write ("wb", or "w" for text with newline="") that replaces `path` when the
    block ends without an error; on an error it is removed and `path` stays as it was. For
    output too large to build in memory first (a run's log, say)."""
    if mode not in ("wb", "w"):
        raise ValueError(f"atomic_file writes in mode 'wb' or 'w', not {mode!r}")
    path = Path(path)
    if path.is_dir():
        raise IsADirectoryError(errno.EISDIR, "is a folder, not a file", str(path))
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    except OSError as exc:  # name the file asked for, not the temporary one beside it
        raise OSError(exc.errno, f"cannot write there ({exc.strerror})", str(path)) from None
    try:
        os.fchmod(fd, _FILE_MODE)
        with os.fdopen(fd, mode, **({"newline": ""} if mode == "w" else {})) as f:
            yield f
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise


def write_bytes_atomic(path: Path, data: bytes) -> None:
    with atomic_file(path, "wb") as f:
        f.write(data)


def write_text_atomic(path: Path, text: str) -> None:
    write_bytes_atomic(path, text.encode())


def write_json_atomic(path: Path, obj) -> None:
    write_text_atomic(path, json.dumps(obj, indent=2, sort_keys=False) + "\n")


def with_marked_block(text: str, name: str, block: str) -> str:
    """text with what lies between its one `<!-- NAME:begin -->` line and `<!-- NAME:end -->` line
    replaced by block (a generated table in a README)."""
    from .errors import UserError

    begin, end = f"<!-- {name}:begin -->", f"<!-- {name}:end -->"
    if text.count(begin) != 1 or text.count(end) != 1 or text.index(begin) > text.index(end):
        raise UserError(f"needs one {begin} … {end} pair")
    head, rest = text.split(begin, 1)
    _, tail = rest.split(end, 1)
    return f"{head}{begin}\n{block}\n{end}{tail}"


def replace_marked_block(path: Path, name: str, block: str) -> None:
    """with_marked_block on a file, written atomically."""
    from .errors import UserError

    path = Path(path)
    try:
        new = with_marked_block(path.read_text(), name, block)
    except UserError as exc:
        raise UserError(f"{path}: {exc}") from None
    write_text_atomic(path, new)
