"""NOPE checkpoints: the format, saving and loading, the model they hold, the slim export,
and the shipped default model.

A checkpoint is a torch-saved dict:
    format        CHECKPOINT_FORMAT
    model_conf    the model's whole conf (its decision settings included), so that a
                  checkpoint never depends on NOPE.default_conf
    model         the state dict (float16 in an export)
and, from nope.train: optimizer, schedule, epoch, history, train_config, data, and extras
such as the codec's codebooks (v2x.over_codec); an export keeps all but optimizer and
schedule.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import torch

from nope.model import NOPE
from nope.predict import update_geomatch

CHECKPOINT_FORMAT = "nope-v2x-checkpoint"
DEFAULT_CHECKPOINT = Path(__file__).parent / "assets" / "nope-default.pt"


def checkpoint_state(model: NOPE, **extras: Any) -> dict[str, Any]:
    """The entries every checkpoint has, for `model`, plus `extras`."""
    return {
        "format": CHECKPOINT_FORMAT,
        "model_conf": model.conf.__dict__,
        "model": model.state_dict(),
        **extras,
    }


def save_checkpoint(path: Path, state: dict[str, Any]) -> None:
    """Write atomically: a crash mid-save never leaves a truncated checkpoint."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    torch.save(state, tmp)
    os.replace(tmp, path)


def load_checkpoint(path: str | Path) -> dict[str, Any]:
    """The state saved at `path`; a missing, unreadable or foreign file raises."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"checkpoint not found: {path}")
    try:
        state = torch.load(path, map_location="cpu", weights_only=False)
    except Exception as error:  # torch raises many types for a bad file
        raise ValueError(f"checkpoint {path} is unreadable: {error}") from None
    if not isinstance(state, dict) or state.get("format") != CHECKPOINT_FORMAT:
        raise ValueError(f"{path} is not a nope-v2x checkpoint")
    return state


def model_from_checkpoint(state: dict[str, Any]) -> NOPE:
    """The model of a checkpoint state, in float32 and eval mode (eager: see NOPE.compile).

    Its geometric matcher's settings are checked here, so a bad checkpoint fails at load."""
    model = NOPE(state["model_conf"])
    update_geomatch(model, {})
    weights = {k: v.float() if v.is_floating_point() else v for k, v in state["model"].items()}
    model.load_state_dict(weights)
    model.eval()
    return model


def load_model(checkpoint: str | Path | None = None) -> tuple[NOPE, dict[str, Any]]:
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


def export(state: dict[str, Any], path: str | Path) -> int:
    """Write a small inference-only checkpoint (float16 weights, no optimizer); returns bytes."""
    slim = {k: v for k, v in state.items() if k not in ("optimizer", "schedule")}
    slim["model"] = {k: v.half() if v.is_floating_point() else v for k, v in state["model"].items()}
    save_checkpoint(Path(path), slim)
    return Path(path).stat().st_size
