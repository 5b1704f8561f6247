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


def deterministic(max_examples: int):
    """Hypothesis settings with the same cases on every run, so CI is deterministic."""
    from hypothesis import HealthCheck, settings

    return settings(
        max_examples=max_examples,
        deadline=None,
        derandomize=True,
        database=None,
        suppress_health_check=[HealthCheck.too_slow],
    )
