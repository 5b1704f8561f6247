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
