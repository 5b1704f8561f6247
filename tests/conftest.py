from pathlib import Path

import pytest

from v2x.pairs import generate
from v2x.world import DatasetConfig


@pytest.fixture(scope="session")
def small_dataset(tmp_path_factory) -> Path:
    """A 400-pair dataset of the default world (train and test towns)."""
    config = DatasetConfig()
    config.sampling.test_fraction = 0.25
    return generate(config, tmp_path_factory.mktemp("data") / "small", 400, seed=11, workers=1)


@pytest.fixture(scope="session")
def tracks_dataset(tmp_path_factory) -> Path:
    """6 tracks of 30 steps (3 train, 3 test) of the default world (format version 2)."""
    from v2x.sequences import SequenceConfig, generate_tracks

    config = DatasetConfig()
    config.sampling.test_fraction = 0.5
    out = tmp_path_factory.mktemp("tracks") / "t"
    sequences = SequenceConfig(tracks_per_town=3, track_steps=30)
    return generate_tracks(config, sequences, out, tracks=6, seed=21, workers=1)
