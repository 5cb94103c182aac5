"""Checkpoints: plain tensors and JSON metadata, written atomically, loaded without running code.

A checkpoint is one file written with ``torch.save`` of a dict holding only
tensors and a JSON string, and read back with ``torch.load(weights_only=True)``,
which refuses anything that would execute code. It is written to a temporary
file in the same folder and renamed into place, so a kill mid-write leaves the
previous checkpoint intact.
"""

from __future__ import annotations

import json
import os
import tempfile
from pathlib import Path

import numpy as np
import torch

FORMAT = "leader-checkpoint-v1"


class CheckpointError(ValueError):
    """A checkpoint file that cannot be used; the message names the file and the reason."""

    def __init__(self, path, reason: str):
        self.path = str(path)
        super().__init__(f"{path}: {reason}")


def save_checkpoint(path: str | os.PathLike, tensors: dict[str, object], meta: dict) -> Path:
    """Write tensors (torch tensors, numpy arrays, numbers) and JSON metadata atomically."""
    payload = {}
    for k, v in tensors.items():
        if isinstance(v, torch.Tensor):
            payload[k] = v.detach().cpu().clone()
        else:
            payload[k] = torch.as_tensor(np.asarray(v))
    payload["__meta__"] = json.dumps({"format": FORMAT, **meta}, sort_keys=True)
    return atomic_save(path, payload)


def atomic_save(path: str | os.PathLike, payload: dict) -> Path:
    """``torch.save`` of ``payload`` to a temporary file beside ``path``, renamed into place.

    A kill mid-write leaves the file that was there intact. Keep ``payload`` to
    what ``torch.load(weights_only=True)`` reads back (tensors, numbers,
    strings, and lists and dicts of them).
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as f:
            torch.save(payload, f)
            f.flush()
            os.fsync(f.fileno())
        # mkstemp makes the file private; a checkpoint gets the permissions of any other new file
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)
    return path


def read_payload(path: Path) -> dict:
    """The dict a checkpoint file holds (tensors only: ``weights_only``).

    Raises:
        CheckpointError: a missing file, or one torch cannot read, or one that holds no dict.
    """
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(path, "no such file")
    try:
        payload = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # torch raises many types for broken files
        raise CheckpointError(path, f"cannot be read as a checkpoint ({type(exc).__name__}: {exc})") from None
    if not isinstance(payload, dict):
        raise CheckpointError(path, "not a checkpoint (no dict of tensors)")
    return payload


def load_checkpoint(path: str | os.PathLike) -> tuple[dict[str, torch.Tensor], dict]:
    """Read a checkpoint: (tensors, metadata).

    Raises:
        CheckpointError: missing, truncated or corrupt file, or not a checkpoint of this project.
    """
    path = Path(path)
    payload = read_payload(path)
    if "__meta__" not in payload:
        raise CheckpointError(path, "not a LEADER checkpoint (no metadata)")
    try:
        meta = json.loads(payload.pop("__meta__"))
    except (TypeError, ValueError) as exc:
        raise CheckpointError(path, f"metadata is not JSON: {exc}") from None
    if meta.get("format") != FORMAT:
        raise CheckpointError(path, f"format {meta.get('format')!r}, expected {FORMAT!r}")
    return payload, meta
