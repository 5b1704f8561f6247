"""Bad input to `v2x`: one clear line, a non-zero exit, no traceback, and no work lost.

Output paths are checked before any work starts, so these runs end within seconds.
"""

from __future__ import annotations

import subprocess
import sys

import pytest
from helpers import v2x

UNWRITABLE = "/proc/v2x-test"  # nothing can be created here, not even by root


def assert_one_line_error(result: subprocess.CompletedProcess, *expected: str) -> None:
    assert result.returncode == 2, (result.stdout, result.stderr)
    assert "Traceback" not in result.stderr
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1, result.stderr
    for text in expected:
        assert text in lines[0], lines[0]


def unwritable_runs(data, tmp_path) -> dict[str, list]:
    """Every subcommand that writes, each with an output it cannot write."""
    return {
        "dataset": ["dataset", "--out", f"{UNWRITABLE}/d", "--pairs", 5],
        "show": ["show", data, "--out", f"{UNWRITABLE}/pair.png"],
        "train": ["train", "--data", data, "--out", f"{UNWRITABLE}/c.pt", "--epochs", 1],
        "train --export": [
            *("train", "--data", data, "--out", tmp_path / "c.pt"),
            *("--export", f"{UNWRITABLE}/e.pt"),
        ],
        "evaluate": ["evaluate", "--data", data, "--json", f"{UNWRITABLE}/m.json"],
        "emulate --report": ["emulate", "--report", f"{UNWRITABLE}/r.json"],
        "emulate --events": ["emulate", "--events", f"{UNWRITABLE}/e.jsonl"],
        "bench": ["bench", "channel", "--quick", "--out", f"{UNWRITABLE}/b"],
    }


@pytest.mark.parametrize(
    "name",
    [
        "dataset",
        "show",
        "train",
        "train --export",
        "evaluate",
        "emulate --report",
        "emulate --events",
        "bench",
    ],
)
def test_every_subcommand_refuses_an_unwritable_output_before_working(
    name, small_dataset, tmp_path
):
    result = v2x(*unwritable_runs(small_dataset, tmp_path)[name], cwd=tmp_path)
    assert_one_line_error(result, UNWRITABLE, "cannot create a file in")
    assert not (tmp_path / "c.pt").exists()  # training never started


def test_a_directory_where_a_file_is_expected(small_dataset, tmp_path):
    assert_one_line_error(v2x("emulate", "--report", tmp_path), "is a directory")
    assert_one_line_error(
        v2x("evaluate", "--data", small_dataset, "--json", tmp_path), "is a directory"
    )


def test_show_needs_a_supported_image_extension(small_dataset, tmp_path):
    result = v2x("show", small_dataset, "--out", tmp_path / "figure")
    assert_one_line_error(result, "unsupported extension", ".png")


def test_evaluate_an_empty_split(tmp_path):
    data = tmp_path / "one"
    assert v2x("dataset", "--out", data, "--pairs", 1, "--quiet").returncode == 0
    result = v2x("evaluate", "--data", data, "--json", tmp_path / "m.json")
    assert_one_line_error(result, "no test pairs")


def test_train_on_too_few_pairs(tmp_path):
    data = tmp_path / "tiny"
    assert v2x("dataset", "--out", data, "--pairs", 2, "--quiet").returncode == 0
    result = v2x("train", "--data", data, "--out", tmp_path / "c.pt", "--epochs", 1)
    assert_one_line_error(result, "cannot fit the codec's codebooks", "--no-codec")


def test_budget_below_the_smallest_packet(small_dataset, tmp_path):
    assert_one_line_error(v2x("emulate", "--budget", 10), "smallest packet")
    result = v2x("evaluate", "--data", small_dataset, "--budget", 10, "--json", tmp_path / "m")
    assert_one_line_error(result, "smallest packet")


def test_more_vehicles_than_the_world_says_how_to_raise_it():
    assert_one_line_error(v2x("emulate", "--vehicles", 100), "24 connected vehicles", "--config")


def test_a_router_that_cannot_listen_says_so_before_it_claims_to_listen():
    for endpoint in ("garbage", "tcp/127.0.0.1:99999"):
        result = v2x("router", "--listen", endpoint, timeout=60)
        assert_one_line_error(result, "cannot listen on", endpoint)
        assert "listening" not in result.stdout
        assert ".rs:" not in result.stderr  # no Rust source locations


def test_connect_to_nothing_fails_fast():
    result = v2x("emulate", "--connect", "tcp/127.0.0.1:1", timeout=60)
    assert_one_line_error(result, "--connect tcp/127.0.0.1:1", "v2x router --listen")


@pytest.mark.parametrize("workers", ["0", "-3"])
def test_workers_below_one(workers, tmp_path):
    result = v2x("dataset", "--out", tmp_path / "d", "--pairs", 5, "--workers", workers)
    assert result.returncode == 2 and "argument --workers" in result.stderr
    assert "Traceback" not in result.stderr


def test_a_lone_ego_is_warned_about_and_the_run_goes_on(monkeypatch, capsys):
    import v2x.emulator.orchestrator as orchestrator
    from v2x.cli import main

    asked = []

    def emulate(options, printer):  # the run itself is not what this test is about
        asked.append(options)
        return {}, 0

    monkeypatch.setattr(orchestrator, "emulate", emulate)
    assert main(["emulate", "--vehicles", "1"]) == 0
    assert asked and asked[0].vehicles == 1
    assert "warning: a lone ego" in capsys.readouterr().err


def test_stats_into_a_closed_pipe_is_quiet(small_dataset):
    process = subprocess.Popen(
        [sys.executable, "-m", "v2x", "stats", str(small_dataset)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    process.stdout.close()  # the reader is gone before the first line: `| head -0`
    err = process.stderr.read()
    assert process.wait(timeout=120) == 1
    assert err == ""


def test_version():
    result = v2x("--version")
    assert result.returncode == 0 and result.stdout.startswith("v2x 0.")
