"""File I/O: atomic writes (results appear whole or not at all), CSV text of rows, checked reads of user files."""

from __future__ import annotations

import csv
import io
import os
import tempfile
from pathlib import Path

import numpy as np


def atomic_write_bytes(path, data: bytes) -> None:
    """Write ``data`` to ``path`` through a temporary file and a rename.

    The temporary file lives in the target directory (same file system), is
    flushed and fsync'ed, then renamed over ``path``; a crash leaves either
    the old file or the new one, never a half-written file.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        os.chmod(tmp, _file_mode(path))  # mkstemp makes 0600; give the file the usual permissions
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
        raise


def _file_mode(path: Path) -> int:
    """The mode of an existing file, or 0666 minus the umask for a new one."""
    try:
        return path.stat().st_mode & 0o777
    except FileNotFoundError:
        umask = os.umask(0)
        os.umask(umask)
        return 0o666 & ~umask


def atomic_write_text(path, text: str) -> None:
    """Write UTF-8 ``text`` to ``path`` atomically (see :func:`atomic_write_bytes`)."""
    atomic_write_bytes(path, text.encode("utf-8"))


def read_user_text(path, what: str, error: type, encoding: str = "utf-8") -> str:
    """The text of a user's file, or ``error`` (an exception class) naming the file and what went wrong.

    ``what`` names the kind of file in the message ("robot file", "measurement file").
    """
    path = Path(path)
    try:
        return path.read_text(encoding=encoding)
    except OSError as exc:
        raise error(f"{path}: cannot read {what}: {exc.strerror}") from None
    except UnicodeDecodeError:
        raise error(f"{path}: not a UTF-8 text file") from None


def _cell(v):
    if isinstance(v, (bool, np.bool_)):
        return "true" if v else "false"
    if isinstance(v, (float, np.floating)):
        return repr(float(v))
    if isinstance(v, np.integer):
        return str(int(v))
    return v


def columns_to_csv(columns) -> str:
    """CSV text of ``{name: values}`` columns of equal length: the bytes :func:`rows_to_csv` writes for the same
    values as rows.

    For long tables: one formatting pass per column instead of one dict per row.
    """
    names = list(columns)
    cells = [[_cell(v) for v in (np.asarray(col).tolist() if isinstance(col, np.ndarray) else col)]
             for col in columns.values()]
    if len({len(c) for c in cells}) > 1:
        raise ValueError(f"columns of different lengths: {[len(c) for c in cells]}")
    out = io.StringIO()
    writer = csv.writer(out, lineterminator="\n")
    writer.writerow(names)
    writer.writerows(zip(*cells))
    return out.getvalue()


def rows_to_csv(rows) -> str:
    """CSV text of dict rows (floats at full precision, so equal numbers give equal bytes)."""
    out = io.StringIO()
    writer = csv.DictWriter(out, fieldnames=list(rows[0]), lineterminator="\n")
    writer.writeheader()
    for row in rows:
        writer.writerow({k: _cell(v) for k, v in row.items()})
    return out.getvalue()
