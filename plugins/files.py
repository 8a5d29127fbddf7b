"""Atomic file writes: the one way fetchcarry writes a file that another process may read.

Why one helper: the project had fifteen hand-rolled copies of "temp file, then rename", and they had drifted
apart: some left the file at mkstemp's mode 0600 (a dataset's manifest.json and instructions.json were
private to whoever built them), some did not fsync, some left the temp file behind when the writer raised.
It lives in `plugins/` because that is the one package every other one (worlds, skills, retrieval,
orchestrator, bench) already imports and that imports none of them.

The contract of `atomic_write` (the bytes, text and JSON variants are thin wrappers over it):
- a reader sees the old file or the whole new one, never a part: the data goes to a temp file in the same
  folder (so the rename cannot cross file systems), is fsynced, then renamed over `path`;
- if anything raises on the way (the writer, a serializer, a full disk), `path` keeps what it held and the
  temp file is removed;
- the file ends at `mode`, 0644 by default (readable by everyone, as an ordinary result file should be), not
  mkstemp's 0600; a file that holds a secret passes `mode=0o600`. A fixed mode rather than one derived from
  the umask, because reading the umask means setting it, which races with other threads creating files.
"""

from __future__ import annotations

import json
import os
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

DEFAULT_MODE = 0o644
SECRET_MODE = 0o600


def atomic_write(path: Path | str, write: Callable[[Path], Any], *, mode: int = DEFAULT_MODE,
                 suffix: str = "") -> Path:
    """Run `write(tmp)` to fill a temp file beside `path`, fsync it, set `mode`, rename it to `path`.

    `write` gets the temp file's path (so libraries that only write to a path, such as safetensors, PIL,
    matplotlib or an ffmpeg writer, can be used); it may replace or truncate that file but must not move it.
    `suffix` ends the temp file's name, for writers that pick the format from it (".png", ".mp4"). The
    parent folder is created if missing. Returns `path`."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, name = tempfile.mkstemp(prefix=f".{path.name}.", suffix=suffix, dir=path.parent)
    os.close(fd)
    tmp = Path(name)
    try:
        write(tmp)
        fd = os.open(tmp, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)
        os.chmod(tmp, mode)
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return path


def atomic_write_bytes(path: Path | str, data: bytes, *, mode: int = DEFAULT_MODE) -> Path:
    """`data` as the whole of `path`, atomically (see `atomic_write`)."""
    return atomic_write(path, lambda tmp: tmp.write_bytes(data), mode=mode)


def atomic_write_text(path: Path | str, text: str, *, mode: int = DEFAULT_MODE) -> Path:
    """`text`, UTF-8 encoded, as the whole of `path`, atomically (see `atomic_write`)."""
    return atomic_write_bytes(path, text.encode("utf-8"), mode=mode)


def atomic_write_json(path: Path | str, data: Any, *, mode: int = DEFAULT_MODE, **options: Any) -> Path:
    """`data` as JSON at `path`, atomically (see `atomic_write`); `options` go to `json.dumps` (indent,
    sort_keys, allow_nan). Serialized before the temp file is made, so data that does not serialize leaves
    `path` as it was."""
    return atomic_write_text(path, json.dumps(data, **options), mode=mode)


def cache_root() -> Path:
    """Where fetchcarry keeps files it generates and can always make again (the planner's URDF, the
    simulator's Fetch URDF, texture maps): `$FETCHCARRY_CACHE`, else `~/.cache/fetchcarry`. One variable for
    all of them, so that one setting moves (or isolates, in tests) every cache."""
    return Path(os.environ.get("FETCHCARRY_CACHE") or Path.home() / ".cache" / "fetchcarry")
