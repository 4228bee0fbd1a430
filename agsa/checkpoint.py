"""Checkpoints: every network, optimizer, buffer and RNG state of a run, in one file.

A run resumed from a checkpoint continues rather than restarts: with the same seed it
produces bit-for-bit the same actions, takeovers and weights as the uninterrupted run
(tests/agsa/test_checkpoint.py). The loop is checkpointed between episodes, where the
simulator's own state is just "which map comes next".

The file is written to a temporary name and renamed, so a crash while saving never
leaves a truncated checkpoint behind.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import torch

from agsa.errors import UserError
from agsa.loop import InteractionLoop
from agsa.trainer import Trainer

FORMAT_VERSION = 1


def save_checkpoint(
    path: str | Path, trainer: Trainer, loop: InteractionLoop | None = None, extra: dict[str, Any] | None = None
) -> Path:
    """Write trainer (+ loop, at an episode boundary) state; returns the path."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    payload = {
        "format_version": FORMAT_VERSION,
        "condition": trainer.condition.name,
        "trainer": trainer.state_dict(),
        "loop": loop.state_dict() if loop is not None else None,
        "extra": extra or {},
    }
    tmp = path.with_name(path.name + ".tmp")
    torch.save(payload, tmp)
    os.replace(tmp, path)
    return path


def load_checkpoint(
    path: str | Path, trainer: Trainer, loop: InteractionLoop | None = None
) -> dict[str, Any]:
    """Restore a checkpoint into freshly built objects of the same condition; returns ``extra``."""
    path = Path(path)
    if not path.exists():
        raise UserError(f"checkpoint not found: {path}")
    # Our own file with numpy RNG states and dataclasses inside: a full (non weights-only) load.
    payload = torch.load(path, map_location="cpu", weights_only=False)  # noqa: S614
    if payload.get("format_version") != FORMAT_VERSION:
        raise UserError(f"{path}: checkpoint format {payload.get('format_version')} is not {FORMAT_VERSION}")
    if payload["condition"] != trainer.condition.name:
        raise UserError(
            f"{path}: checkpoint is of condition '{payload['condition']}', not '{trainer.condition.name}'"
        )
    trainer.load_state_dict(payload["trainer"])
    if loop is not None and payload["loop"] is not None:
        # The acting copies' weights and RNG states come from the loop's own state (they may lag
        # the trainer's weights by up to publish_every steps).
        loop.load_state_dict(payload["loop"])
    return payload["extra"]
