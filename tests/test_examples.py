"""The user documentation's examples stay complete and true.

- examples/world.json is a complete `--config` file with every key at its default, and the
  README's configuration table lists every key;
- every ```python block of README.md runs as written.
"""

from __future__ import annotations

import dataclasses
import json
import re
from pathlib import Path

import pytest

from v2x.world import DatasetConfig, SamplingConfig, WorldConfig

ROOT = Path(__file__).resolve().parent.parent
EXAMPLE = ROOT / "examples" / "world.json"
README = ROOT / "README.md"


def field_names(kind: type) -> set[str]:
    return {f.name for f in dataclasses.fields(kind)}


def test_example_world_config_loads_and_equals_the_defaults():
    assert DatasetConfig.load(EXAMPLE) == DatasetConfig()


def test_example_world_config_is_complete():
    data = json.loads(EXAMPLE.read_text())
    assert set(data) == {"world", "sampling"}
    assert set(data["world"]) == field_names(WorldConfig)
    assert set(data["sampling"]) == field_names(SamplingConfig)


def test_readme_configuration_table_names_every_key():
    text = README.read_text()
    section = text.split("## Configuration", 1)[1].split("\n## ", 1)[0]
    named = set(re.findall(r"`([a-z0-9_]+)`", section))
    missing = (field_names(WorldConfig) | field_names(SamplingConfig)) - named
    assert not missing, f"README's configuration table does not name {sorted(missing)}"


def python_blocks(path: Path) -> list[str]:
    return re.findall(r"^```python\n(.*?)^```", path.read_text(), re.MULTILINE | re.DOTALL)


def test_readme_has_python_examples():
    assert len(python_blocks(README)) >= 2  # the codec and the model


@pytest.mark.parametrize("index", range(len(python_blocks(README))))
def test_readme_python_block_runs(index, tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    code = python_blocks(README)[index]
    exec(compile(code, f"README.md python block {index + 1}", "exec"), {"__name__": "__readme__"})
