"""Atomic file output: the one implementation behind every file geardyn writes.

A file is written under a temporary name in the destination's own folder (the same file
system), flushed to disk, given the mode a newly created file gets (0666 less the umask;
``mkstemp``'s private 0600 would otherwise survive the rename), and renamed over the
destination with ``os.replace``, which is atomic on POSIX and Windows. An exception or an
interrupt before the rename deletes the temporary file. So a destination is either its
old complete version or its new complete version, never half-written, and a crashed
writer leaves no stray file.

This module sits below the three layers (engine, driveline, pipeline) because writers in
two of them use it: the driveline's map files (NetCDF, written by xarray to a path) and
the pipeline's figures, tables, claims and cache (written through a file object,
:func:`geardyn.pipeline.files.atomic_open`).
"""
from __future__ import annotations

import contextlib
import os
import tempfile
from pathlib import Path

_UMASK = os.umask(0)    # read once (and set back at once): the mode new files get
os.umask(_UMASK)


@contextlib.contextmanager
def atomic_path(path):
    """A temporary path beside ``path`` to write the new file to; on leaving the block it is
    synced, given a new file's mode and renamed onto ``path``; on any exception (including
    KeyboardInterrupt) it is deleted and ``path`` is left as it was."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    os.close(fd)
    try:
        yield Path(tmp)
        with open(tmp, "rb") as fh:
            os.fsync(fh.fileno())
        os.chmod(tmp, 0o666 & ~_UMASK)
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise
