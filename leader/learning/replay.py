"""A fixed-size replay buffer of planner experience (b, z, q, V-hat, GRU states).

The GRU cells carry history within an episode. Each sample stores the hidden
states the generator and the critic had when the step was planned, so a
batch of single steps can be replayed exactly (the states are treated as
inputs, not trained through: truncated backpropagation of length one).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

FIELDS = ("b", "z", "mask", "q", "value", "h_gen", "h_critic")
OPTIONAL_FIELDS = ("q_ttc",)
"""Stored beside :data:`FIELDS`, zero where a sample (or an older checkpoint) has none: ``q_ttc``
(N, M), DESPOT-TTC's attention at the step, the warm start's target (``LearnerConfig.warm_start``)."""


@dataclass(frozen=True)
class Sample:
    """One planning step, encoded.

    Attributes:
        b: (b_dim,) encoded belief.
        z: (z_dim,) encoded observation.
        mask: (N, M) valid intentions.
        q: (N, M) the attention the planner used.
        value: the planner's value estimate V-hat.
        h_gen: (hidden,) generator GRU state before this step.
        h_critic: (hidden,) critic GRU state before this step.
    """

    b: np.ndarray
    z: np.ndarray
    mask: np.ndarray
    q: np.ndarray
    value: float
    h_gen: np.ndarray
    h_critic: np.ndarray


class ReplayBuffer:
    """Ring buffer; the oldest samples are overwritten once full."""

    def __init__(self, capacity: int, b_dim: int, z_dim: int, num_slots: int, num_intentions: int, hidden: int):
        if capacity < 1:
            raise ValueError("capacity must be at least 1")
        self.capacity = int(capacity)
        n, m = num_slots, num_intentions
        self._data = {
            "b": np.zeros((capacity, b_dim), np.float32),
            "z": np.zeros((capacity, z_dim), np.float32),
            "mask": np.zeros((capacity, n, m), np.bool_),
            "q": np.zeros((capacity, n, m), np.float32),
            "value": np.zeros(capacity, np.float32),
            "h_gen": np.zeros((capacity, hidden), np.float32),
            "h_critic": np.zeros((capacity, hidden), np.float32),
            "q_ttc": np.zeros((capacity, n, m), np.float32),
        }
        self.size = 0
        self.cursor = 0
        self.total_added = 0

    def __len__(self) -> int:
        return self.size

    def add(self, sample: Sample) -> None:
        k = self.cursor
        for name in FIELDS:
            self._data[name][k] = getattr(sample, name)
        for name in OPTIONAL_FIELDS:
            self._data[name][k] = 0.0
        self.cursor = (k + 1) % self.capacity
        self.size = min(self.size + 1, self.capacity)
        self.total_added += 1

    def add_batch(self, arrays: dict[str, np.ndarray]) -> None:
        """Append rows: one array per field of :data:`FIELDS` (and optionally :data:`OPTIONAL_FIELDS`),
        all with the same first axis."""
        n = len(arrays["value"])
        if n > self.capacity:
            arrays = {k: v[n - self.capacity:] for k, v in arrays.items()}
            self.total_added += n - self.capacity
            n = self.capacity
        idx = (self.cursor + np.arange(n)) % self.capacity
        for name in FIELDS + OPTIONAL_FIELDS:
            self._data[name][idx] = arrays[name] if name in arrays else 0.0
        self.cursor = int((self.cursor + n) % self.capacity)
        self.size = min(self.size + n, self.capacity)
        self.total_added += n

    def sample(self, batch: int, rng: np.random.Generator) -> dict[str, np.ndarray]:
        """A batch drawn uniformly with replacement."""
        if self.size == 0:
            raise ValueError("the replay buffer is empty")
        idx = rng.integers(0, self.size, size=batch)
        return {name: arr[idx] for name, arr in self._data.items()}

    def state_dict(self) -> dict:
        """Plain arrays and numbers (for a checkpoint)."""
        out = {f"replay.{k}": v[: self.size].copy() for k, v in self._data.items()}
        out.update({"replay.size": self.size, "replay.cursor": self.cursor, "replay.total_added": self.total_added})
        return out

    def load_state_dict(self, state: dict) -> None:
        size = int(state["replay.size"])
        if size > self.capacity:
            raise ValueError(f"checkpoint holds {size} samples, more than the capacity {self.capacity}")
        for k, arr in self._data.items():
            if k in OPTIONAL_FIELDS and f"replay.{k}" not in state:
                arr[:] = 0.0
                continue
            src = np.asarray(state[f"replay.{k}"])
            if src.shape[1:] != arr.shape[1:]:
                raise ValueError(f"replay field {k} has shape {src.shape[1:]}, expected {arr.shape[1:]}")
            arr[:size] = src
        self.size = size
        self.cursor = int(state["replay.cursor"])
        self.total_added = int(state["replay.total_added"])
