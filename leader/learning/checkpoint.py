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
import subprocess
import tempfile
from functools import lru_cache
from pathlib import Path

import numpy as np
import torch

FORMAT = "leader-checkpoint-v1"

COMMIT = "commit"
"""The metadata key of the source commit a checkpoint was trained on (:func:`source_commit`); a run
resumed on other code also lists every commit it ran on, in order, under ``commits``."""

_ROOT = Path(__file__).resolve().parents[2]


@lru_cache(maxsize=1)
def source_commit() -> str:
    """The commit of the code that runs (looked up once per process: the code it imported): ``git rev-parse`` of the checkout it was imported from (12 hex
    digits), with ``+dirty`` where tracked files differ from it; outside a git checkout (an installed
    wheel) the package's name and version, e.g. ``leader-py 0.1.0``."""
    try:
        head = subprocess.run(["git", "-C", str(_ROOT), "rev-parse", "--short=12", "HEAD"], capture_output=True,
                              text=True, timeout=10)
        if head.returncode == 0 and (_ROOT / "leader").is_dir() and (_ROOT / ".git").exists():
            dirty = subprocess.run(["git", "-C", str(_ROOT), "status", "--porcelain", "--untracked-files=no"],
                                   capture_output=True, text=True, timeout=10)
            return head.stdout.strip() + ("+dirty" if dirty.returncode != 0 or dirty.stdout.strip() else "")
    except (OSError, subprocess.SubprocessError):
        pass
    from importlib.metadata import PackageNotFoundError, version

    try:
        return f"leader-py {version('leader-py')}"
    except PackageNotFoundError:
        return "unknown"


def with_commit(meta: dict, previous: dict | None = None) -> dict:
    """``meta`` with :data:`COMMIT` (the first commit the run was trained on) and ``commits`` (every
    one, in order), carried over from the run's ``previous`` metadata and this process's commit. A run
    resumed from a checkpoint that recorded none starts its list with ``not recorded``."""
    previous = previous or {}
    commits = list(previous.get("commits") or [previous.get(COMMIT) or "not recorded"] if previous else [])
    mine = source_commit()
    if not commits or commits[-1] != mine:
        commits.append(mine)
    return {**meta, COMMIT: commits[0], "commits": commits}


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
