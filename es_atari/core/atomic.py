"""Whole files or none: the one way es-atari writes a file that another process, a later start
or a reader may open (run logs, checkpoints, the noise table, videos).

`replaced(path)` gives a temporary file beside `path`, `.<name>.<random>.tmp`; when the block
ends without an error, the file is fsynced, made readable by all (mkstemp makes it private) and
renamed over `path`, which POSIX makes atomic within a file system: a reader or a crash sees the
old file or the new one, never half of one. On an error the temporary file is removed; a crash
leaves only it, which the next start of a run removes (es_atari/core/runlog.py `leftovers`).
"""

from __future__ import annotations

import contextlib
import os
import tempfile
from collections.abc import Iterator
from pathlib import Path

TEMPORARY = ".{name}.*.tmp"  # what `replaced` names its temporary file, as a glob


@contextlib.contextmanager
def replaced(path: Path) -> Iterator[Path]:
    """A temporary path to write `path`'s new content to (the module docstring)."""
    tmp: Path | None = None
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, name = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
        os.close(fd)
        tmp = Path(name)
        yield tmp
        with open(tmp, "rb") as f:
            os.fsync(f.fileno())
        os.chmod(tmp, 0o644)
        os.replace(tmp, path)
    except BaseException:
        if tmp is not None:
            with contextlib.suppress(OSError):  # a read-only file system refuses this too
                tmp.unlink(missing_ok=True)
        raise
