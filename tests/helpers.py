"""Helpers shared by several test files (pytest puts tests/ on sys.path)."""

from __future__ import annotations

import subprocess
import sys
import time


def v2x(*args, cwd=None, timeout: float = 300) -> subprocess.CompletedProcess:
    """Run the `v2x` command in a fresh interpreter, capturing its output."""
    return subprocess.run(
        [sys.executable, "-m", "v2x", *map(str, args)],
        capture_output=True,
        text=True,
        cwd=cwd,
        timeout=timeout,
    )


def wait_until(condition, timeout: float = 5.0) -> bool:
    """Poll `condition` until it holds or `timeout` seconds pass; returns its last value."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if condition():
            return True
        time.sleep(0.005)
    return condition()
