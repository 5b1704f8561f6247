"""Output paths, checked before the work starts, and results that survive a failed write.

Every command that writes a file checks its path first (`check_file`, `check_directory`),
so a long run is never lost at the end to a typo or a read-only directory. If the write
still fails at the end (the disk filled up, the directory went away), `write_text` puts the
text in the temporary directory instead and says where.

The checks try the write itself (a probe file in the directory), not only the permission
bits: root may pass os.access() on a directory it cannot write, such as /proc.
"""

from __future__ import annotations

import os
import sys
import tempfile
from collections.abc import Sequence
from pathlib import Path


class OutputError(ValueError):
    """An output path that cannot be written; the message is one line naming it."""


def _nearest_existing(path: Path) -> Path:
    for candidate in (path, *path.parents):
        if candidate.exists():
            return candidate
    return Path(".")


def _probe(directory: Path, what: str) -> None:
    """Raise OutputError unless a file can be created in `directory` (created if missing)."""
    existing = _nearest_existing(directory)
    if not existing.is_dir():
        raise OutputError(f"{what}: {existing} is not a directory")
    try:
        directory.mkdir(parents=True, exist_ok=True)
        with tempfile.NamedTemporaryFile(dir=directory, prefix=".v2x-probe-"):
            pass
    except OSError as error:
        raise OutputError(
            f"{what}: cannot create a file in {directory} ({error.strerror})"
        ) from None


def check_file(path: str | Path, what: str, extensions: Sequence[str] | None = None) -> Path:
    """`path` as a file that can be written, or OutputError.

    what: how the user named it, e.g. "--report run.json". extensions: the suffixes the
    writer supports (lower case, with the dot), or None for any.
    """
    path = Path(path)
    if path.is_dir() or str(path).endswith(os.sep):
        raise OutputError(f"{what}: {path} is a directory; give a file name")
    if extensions is not None and path.suffix.lower() not in extensions:
        raise OutputError(
            f"{what}: unsupported extension {path.suffix or '(none)'!r}; "
            f"use one of {', '.join(extensions)}"
        )
    if path.exists():
        try:
            with open(path, "ab"):  # appends nothing: the file is left as it is
                pass
        except OSError as error:
            raise OutputError(f"{what}: cannot write {path}: {error.strerror}") from None
    else:
        _probe(path.parent if str(path.parent) else Path("."), what)
    return path


def check_directory(path: str | Path, what: str) -> Path:
    """`path` as a directory that exists, or can be made, and can be written; else OutputError."""
    path = Path(path)
    if path.exists() and not path.is_dir():
        raise OutputError(f"{what}: {path} exists and is not a directory")
    _probe(path, what)
    return path


def fallback_path(path: Path) -> Path:
    """Where the content meant for `path` goes when `path` cannot be written."""
    return Path(tempfile.gettempdir()) / f"v2x-{os.getpid()}-{path.name or 'output'}"


def write_text(path: str | Path, text: str) -> Path:
    """Write `text` to `path` (whole or not at all); returns the path written.

    If `path` cannot be written, the text goes to `fallback_path(path)` with a one-line
    warning on stderr naming both, so a finished computation is never lost.
    """
    path = Path(path)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        partial = path.with_name(path.name + ".tmp")
        partial.write_text(text)
        os.replace(partial, path)
        return path
    except OSError as error:
        safe = fallback_path(path)
        safe.write_text(text)
        print(
            f"v2x: warning: could not write {path} ({error.strerror}); wrote {safe} instead",
            file=sys.stderr,
        )
        return safe
