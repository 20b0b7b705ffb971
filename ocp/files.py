"""Writing result files so that none is ever lost or half-written.

* :func:`atomic_write_text`, :func:`atomic_write_bytes` and :func:`atomic_write`: a file is written under a hidden
  temporary name in its own folder, then renamed into place (a rename within a folder is
  atomic), so a reader sees the old file or the new one, never a part;
* :func:`to_json`: JSON text of results (numpy converted, NaN/inf as null);
* :class:`StagedFolder`: a whole folder assembled beside its destination and swapped in,
  so a re-run replaces a result folder whole.

Every temporary name starts with ".", so what an interruption could leave is hidden, and
every writer removes its own temporary on any exception.
"""

from __future__ import annotations

import json
import math
import os
import shutil
import tempfile
from collections.abc import Callable
from pathlib import Path as FsPath
from typing import Any

import numpy as np

from ocp.interrupts import stop_signals_deferred


def atomic_write(path: str | os.PathLike, write: Callable[[str], Any]) -> None:
    """``write(tmp)`` to a hidden temporary file beside ``path`` (same suffix, so that
    writers which infer the format from it, like matplotlib, work), then rename it to
    ``path``. The temporary is removed on any exception (Ctrl-C included)."""
    target = FsPath(path)
    target.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{target.stem}.", suffix=f".partial{target.suffix}", dir=target.parent)
    os.close(fd)
    try:
        write(tmp)
        os.replace(tmp, target)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def atomic_write_bytes(path: str | os.PathLike, data: bytes) -> None:
    """Write ``data`` to ``path`` atomically, flushed to disk before the rename."""

    def write(tmp: str) -> None:
        with open(tmp, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())

    atomic_write(path, write)


def atomic_write_text(path: str | os.PathLike, text: str) -> None:
    """Write ``text`` (UTF-8) to ``path`` atomically, flushed to disk before the rename."""
    atomic_write_bytes(path, text.encode("utf-8"))


def jsonable(value: Any) -> Any:
    """Numpy scalars/arrays to plain Python, tuples to lists, non-finite floats to None."""
    if isinstance(value, dict):
        return {str(k): jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [jsonable(v) for v in value]
    if isinstance(value, np.ndarray):
        return jsonable(value.tolist())
    if isinstance(value, (np.floating, float)):
        v = float(value)
        return v if math.isfinite(v) else None
    if isinstance(value, np.integer):
        return int(value)
    if isinstance(value, np.bool_):
        return bool(value)
    return value


def to_json(data: dict[str, Any]) -> str:
    """JSON text of ``data`` (see :func:`jsonable`), indented, with a final newline."""
    return json.dumps(jsonable(data), indent=2, sort_keys=False) + "\n"


def process_umask() -> int:
    """The process umask (read by setting and restoring it)."""
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


class StagedFolder:
    """A folder assembled beside ``final`` (in ``.dir``) and swapped in whole by :meth:`commit`.

    Until the swap, ``final`` (if any) is untouched; the swap itself runs with SIGINT and
    SIGTERM deferred, so a stop request can never leave ``final`` missing or
    half-replaced (it is raised as KeyboardInterrupt after the swap). Everything in the
    folder is made readable as the umask allows (temporary files are created owner-only).
    """

    def __init__(self, final: str | os.PathLike) -> None:
        self.final = FsPath(final)
        self.final.parent.mkdir(parents=True, exist_ok=True)
        self.dir = FsPath(tempfile.mkdtemp(prefix=f".{self.final.name}.", suffix=".tmp", dir=self.final.parent))

    def _publish_modes(self) -> None:
        mask = process_umask()
        os.chmod(self.dir, 0o777 & ~mask)
        for root, dirs, files in os.walk(self.dir):
            for d in dirs:
                os.chmod(os.path.join(root, d), 0o777 & ~mask)
            for f in files:
                os.chmod(os.path.join(root, f), 0o666 & ~mask)

    def commit(self) -> None:
        """Swap the staged folder in; a stop request during the swap is raised after it."""
        self._publish_modes()
        with stop_signals_deferred() as late:
            old = None
            if self.final.exists():
                old = self.final.with_name(f".{self.final.name}.old-{os.getpid()}")
                if old.exists():
                    shutil.rmtree(old)
                os.replace(self.final, old)
            os.replace(self.dir, self.final)
            if old is not None:
                shutil.rmtree(old, ignore_errors=True)
        if late:
            raise KeyboardInterrupt

    def discard(self) -> None:
        """Remove the staged folder (the destination stays as it was)."""
        shutil.rmtree(self.dir, ignore_errors=True)


__all__ = ["atomic_write", "atomic_write_bytes", "atomic_write_text", "jsonable", "to_json", "process_umask", "StagedFolder"]
