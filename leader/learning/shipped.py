"""The shipped LEADER checkpoint: the generator every "learned" attention uses by default.

``leader/learning/data/leader.pt`` holds the generator and critic weights and
the metadata of a run of ``leader train`` (exported without its replay buffer
and optimiser state; ``data/README.md`` says how it was made).
"""

from __future__ import annotations

import dataclasses
import hashlib
from pathlib import Path

from leader.attention import BehaviourAttention
from leader.learning.checkpoint import CheckpointError, load_checkpoint, save_checkpoint
from leader.learning.learned_attention import LearnedAttention
from leader.learning.learner import load_generator

SHIPPED = Path(__file__).resolve().parent / "data" / "leader.pt"


def load_learned_attention(checkpoint=None, seed: int = 0, deterministic: bool = False,
                           mix: float | None = None) -> LearnedAttention:
    """The learned attention of ``checkpoint`` (default: the shipped one).

    Args:
        checkpoint: a checkpoint file or a run folder (its ``last.pt``); None for :data:`SHIPPED`.
        seed: seed of the generator's noise stream.
        deterministic: eps = 0 instead of noise.
        mix: the belief's share in q (``NetConfig.mix``) instead of the checkpoint's own
            (which is 0 for checkpoints saved before the mixture existed).

    Raises:
        CheckpointError: the file is missing, corrupt, or holds no usable generator.
    """
    path = _checkpoint_file(checkpoint)
    tensors, meta = load_checkpoint(path)
    return LearnedAttention(load_generator(tensors, meta, str(path), mix=mix), seed=seed, deterministic=deterministic)


def load_learned_attention_with_behaviours(checkpoint=None, seed: int = 0):
    """The learned attention over intentions of ``checkpoint``, with the behaviour belief as the proposal
    over each agent's behaviour towards the ego (:class:`leader.attention.BehaviourAttention`): the
    generator has no output for the behaviours, so it leaves them to the belief."""
    return BehaviourAttention(load_learned_attention(checkpoint, seed=seed), "belief", "leader_beh")


def save_with_mix(dst, mix: float, checkpoint=None) -> Path:
    """Write the networks of ``checkpoint`` (default: the shipped one) with the mixture ``mix`` to ``dst``.

    What evaluating a checkpoint with another mixture takes: the evaluation
    names LEADER's checkpoint by its digest, so runs with two mixtures are
    never mixed up. The copy keeps no replay or optimiser state and records
    its source by digest and mixture (``mixed_from``); the same source and
    mixture give the same bytes.

    Raises:
        CheckpointError: the source does not load.
        ValueError: ``mix`` is outside [0, 1].
    """
    path = _checkpoint_file(checkpoint)
    tensors, meta = load_checkpoint(path)
    net = load_generator(tensors, meta, str(path), mix=mix).config
    keep = {k: v for k, v in tensors.items() if k.startswith(("generator.", "critic."))}
    small = {k: meta[k] for k in ("learner", "updates", "counters", "config") if k in meta}
    digest = hashlib.sha256(path.read_bytes()).hexdigest()
    small.update(net=dataclasses.asdict(net), mixed_from=dict(sha256=digest, mix=meta["net"].get("mix", 0.0)))
    return save_checkpoint(dst, keep, small)


def _checkpoint_file(checkpoint) -> Path:
    """The checkpoint file that ``checkpoint`` names (a file, a run folder, or None for :data:`SHIPPED`)."""
    path = SHIPPED if checkpoint is None else Path(checkpoint)
    if path.is_dir():
        path = path / "last.pt"
    if not path.is_file():
        hint = (" (the shipped checkpoint is missing from this install; train one with `leader train` and "
                "pass --checkpoint)" if checkpoint is None else "")
        raise CheckpointError(path, "no such file" + hint)
    return path
