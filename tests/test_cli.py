import json

import cv2
from helpers import v2x

from v2x.figures import FIGURE_WIDTH_PX


def test_help_lists_the_commands():
    result = v2x("--help")
    assert result.returncode == 0
    for command in ("dataset", "stats", "show", "bench"):
        assert command in result.stdout


def test_dataset_stats_and_show(tmp_path):
    out = tmp_path / "d"
    result = v2x("dataset", "--out", out, "--pairs", 40, "--seed", 2, "--quiet")
    assert result.returncode == 0, result.stderr
    stats = v2x("stats", out, "--json")
    assert stats.returncode == 0
    report = json.loads(stats.stdout)
    assert report["train"]["pairs"] + report["test"]["pairs"] == 40
    assert report["world"] == "builtin"
    text = v2x("stats", out)
    assert "overlap fraction" in text.stdout and "hard negatives" in text.stdout
    png = tmp_path / "pair.png"
    shown = v2x("show", out, "--split", "train", "--pair", 1, "--out", png)
    assert shown.returncode == 0, shown.stderr
    image = cv2.imread(str(png))
    assert image.shape[1] == FIGURE_WIDTH_PX and image.shape[0] > 720
    missing_pair = v2x("show", out, "--pair", 10_000, "--out", png)
    assert missing_pair.returncode == 2 and "out of range" in missing_pair.stderr


def test_bad_input_exits_non_zero_with_a_named_problem(tmp_path):
    result = v2x("stats", tmp_path / "nowhere")
    assert result.returncode == 2 and "not found" in result.stderr
    config = tmp_path / "c.json"
    config.write_text(json.dumps({"world": {"camera_hz": 3}}))
    result = v2x("dataset", "--out", tmp_path / "x", "--pairs", 5, "--config", config)
    assert result.returncode == 2 and "world.camera_hz" in result.stderr
    assert not (tmp_path / "x").exists()
    result = v2x("dataset", "--out", tmp_path / "y", "--pairs", "many")
    assert result.returncode == 2 and "argument --pairs" in result.stderr
    result = v2x("dataset", "--out", tmp_path / "y", "--pairs", 5, "--config", tmp_path / "no")
    assert result.returncode == 2 and "not found" in result.stderr
    result = v2x("emulate", "--alternatives", 0)
    assert result.returncode == 2 and "argument --alternatives" in result.stderr


def test_bench_passes_everything_after_the_name_to_the_benchmark():
    from v2x.cli import build_parser
    from v2x.commands import bench_argv

    parser = build_parser()
    for argv in (
        ["bench", "ceiling", "--out", "x", "--", "--data", "d"],
        ["bench", "ceiling", "--out", "x", "--data", "d"],
        ["bench", "--out", "x", "ceiling", "--data", "d"],
    ):
        got = bench_argv(parser.parse_args(argv))
        assert "--" not in got and got[-2:] == ["--data", "d"]
        last_out = len(got) - 1 - got[::-1].index("--out")  # argparse keeps the last
        assert got[last_out + 1] == "x"


def test_train_help_states_the_defaults_nope_uses():
    """The flags leave their defaults to nope (TrainConfig, NOPE.default_conf); the help
    text that names them must not drift from the values."""
    from nope.model import NOPE
    from nope.train import TrainConfig

    text = " ".join(v2x("train", "--help").stdout.split())
    assert f"TrainConfig's, {TrainConfig.epochs}" in text
    assert f"TrainConfig's, {TrainConfig.batch_size}" in text
    assert f"NOPE.default_conf's, {NOPE.default_conf['dim']}" in text
    assert "dustbin (NOPE.default_conf's)" in text and NOPE.default_conf["head"] == "dustbin"
