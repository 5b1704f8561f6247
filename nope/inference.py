"""Loading a trained NOPE for inference, and the shipped default model."""

from __future__ import annotations

from pathlib import Path

from nope.model import NOPE
from nope.train import load_checkpoint, model_from_checkpoint

DEFAULT_CHECKPOINT = Path(__file__).parent / "assets" / "nope-default.pt"


def load_model(checkpoint: str | Path | None = None) -> tuple[NOPE, dict]:
    """The model in eval mode and its checkpoint state (which may carry a codec codebook).

    Without `checkpoint`, the default model shipped inside the package is used."""
    path = Path(checkpoint) if checkpoint is not None else DEFAULT_CHECKPOINT
    if checkpoint is None and not path.is_file():
        raise FileNotFoundError(
            f"the shipped model {path} is missing; build it with the "
            "command in docs/model.md or pass --checkpoint"
        )
    state = load_checkpoint(path)
    return model_from_checkpoint(state), state
