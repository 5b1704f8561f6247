"""Output paths are checked before the work starts; a failed write at the end loses nothing."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from v2x.outputs import OutputError, check_directory, check_file, fallback_path, write_text

# Root may pass os.access() on /proc, yet nothing can be created there.
UNWRITABLE = "/proc/v2x-test/out.json"


def test_a_writable_file_passes_and_its_missing_parents_are_made(tmp_path):
    path = tmp_path / "new" / "deeper" / "r.json"
    assert check_file(path, "--report") == path
    assert path.parent.is_dir() and not path.exists()
    assert not list(path.parent.iterdir())  # the probe file is gone


def test_an_existing_file_is_left_as_it_was(tmp_path):
    path = tmp_path / "r.json"
    path.write_text("old")
    check_file(path, "--report")
    assert path.read_text() == "old"


def unusable(kind: str, tmp_path):
    """A file path that cannot be written, of each kind."""
    if kind == "a directory":
        return tmp_path
    if kind == "under a file":
        (tmp_path / "f").write_text("")
        return tmp_path / "f" / "r.json"
    return UNWRITABLE


@pytest.mark.parametrize(
    "kind, expected",
    [
        ("a directory", "is a directory"),
        ("under a file", "is not a directory"),
        ("unwritable", "cannot create a file in"),
    ],
)
def test_unusable_files_are_refused_with_one_line(tmp_path, kind, expected):
    with pytest.raises(OutputError) as refused:
        check_file(unusable(kind, tmp_path), "--report x")
    message = str(refused.value)
    assert expected in message and message.startswith("--report x") and "\n" not in message


def test_extensions_are_checked(tmp_path):
    with pytest.raises(OutputError, match="unsupported extension '\\(none\\)'"):
        check_file(tmp_path / "figure", "--out figure", (".png",))
    with pytest.raises(OutputError, match="'.gif'"):
        check_file(tmp_path / "figure.gif", "--out", (".png",))
    assert check_file(tmp_path / "figure.PNG", "--out", (".png",)).name == "figure.PNG"


def test_directories(tmp_path):
    assert check_directory(tmp_path / "a" / "b", "--out").is_dir()
    (tmp_path / "file").write_text("")
    with pytest.raises(OutputError, match="exists and is not a directory"):
        check_directory(tmp_path / "file", "--out")
    with pytest.raises(OutputError, match="cannot create a file in"):
        check_directory("/proc/v2x-test", "--out")


def test_write_text_is_whole_or_falls_back_and_says_where(tmp_path, capsys):
    path = tmp_path / "r.json"
    assert write_text(path, "{}") == path and path.read_text() == "{}"
    assert not list(tmp_path.glob("*.tmp"))
    written = write_text(UNWRITABLE, "the result")
    try:
        assert written == fallback_path(Path(UNWRITABLE))
        assert written.read_text() == "the result"
        err = capsys.readouterr().err
        assert UNWRITABLE in err and str(written) in err and err.count("\n") == 1
    finally:
        os.unlink(written)
