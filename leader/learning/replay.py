"""A fixed-size replay buffer of planner experience (b, z, q, V-hat, GRU states).

The GRU cells carry history within an episode. Each sample stores the hidden
states the generator and the critic had when the step was planned, so a
batch of single steps can be replayed exactly (the states are treated as
inputs, not trained through: truncated backpropagation of length one).

Three buffers of the same rows make up a run's experience: the on-policy
samples (one per decision the actors took), the counterfactual samples (the
same decision's b, z, mask and GRU states, planned again under another q:
see :mod:`leader.learning.actors`), and the held-out groups the critic check
reads (:data:`GROUP_FIELDS` added: which decision a row belongs to, and
whether it is the real plan), which no update ever samples. Only the
on-policy buffer holds :data:`OPTIONAL_FIELDS` (the warm start trains G on the
on-policy states alone; the other two buffers' rows repeat those states).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

FIELDS = ("b", "z", "mask", "q", "value", "h_gen", "h_critic")
GROUP_FIELDS = ("group", "real")
"""A held-out row's decision (an id shared by the real plan and its alternatives) and whether it is the real plan."""
OPTIONAL_FIELDS = ("q_ttc", "q_real", "value_real", "diff_var")
"""Fields a buffer may hold beside its required ones, zero where a sample (or an older checkpoint) has
none: ``q_ttc`` (N, M), DESPOT-TTC's attention at a warm-up step, the warm start's target
(``LearnerConfig.warm_start``); ``q_real`` (N, M) and ``value_real``, a counterfactual row's real plan
(its q and V-hat, same state and random numbers), for the critic's paired loss
(``LearnerConfig.pair_weight``; an all-zero ``q_real`` marks a row without one); ``diff_var``, a
held-out alternative row's variance of one search's difference from its group's real row, over the
group's replans (NaN with one search; the critic check's ceiling, :mod:`leader.learning.critic_check`)."""
PAIR_FIELDS = ("q_real", "value_real")
"""The counterfactual rows' real plan (:data:`OPTIONAL_FIELDS`)."""


@dataclass(frozen=True)
class Sample:
    """One planning step, encoded.

    Attributes:
        b: (b_dim,) encoded belief.
        z: (z_dim,) encoded observation.
        mask: (N, W) valid intentions (W = M, or M + B with behaviours: then the valid behaviours).
        q: (N, W) the attention the planner used (with behaviours: then its behaviour proposal).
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
    """Ring buffer; the oldest samples are overwritten once full.

    Args:
        prefix: the name of its entries in a checkpoint (``replay``, ``cf_replay``, ``heldout``).
        grouped: also hold :data:`GROUP_FIELDS` (the held-out groups).
        optional: which of :data:`OPTIONAL_FIELDS` it holds (zero where a batch or checkpoint lacks them).

    Attributes:
        fields: the fields every batch and checkpoint must carry.
        optional: the optional fields it holds.
    """

    def __init__(self, capacity: int, b_dim: int, z_dim: int, num_slots: int, q_width: int, hidden: int,
                 prefix: str = "replay", grouped: bool = False, optional: tuple[str, ...] = ("q_ttc",)):
        if capacity < 1:
            raise ValueError("capacity must be at least 1")
        unknown = [k for k in optional if k not in OPTIONAL_FIELDS]
        if unknown:
            raise ValueError(f"unknown optional replay fields {unknown}: choose from {', '.join(OPTIONAL_FIELDS)}")
        self.capacity = int(capacity)
        self.prefix = prefix
        self.fields = FIELDS + (GROUP_FIELDS if grouped else ())
        self.optional = tuple(optional)
        n, m = num_slots, q_width
        layout = {"b": ((b_dim,), np.float32), "z": ((z_dim,), np.float32), "mask": ((n, m), np.bool_),
                  "q": ((n, m), np.float32), "value": ((), np.float32), "h_gen": ((hidden,), np.float32),
                  "h_critic": ((hidden,), np.float32), "group": ((), np.int64), "real": ((), np.bool_),
                  "q_ttc": ((n, m), np.float32), "q_real": ((n, m), np.float32), "value_real": ((), np.float32),
                  "diff_var": ((), np.float32)}
        self._data = {k: np.zeros((capacity, *layout[k][0]), layout[k][1]) for k in self.fields + self.optional}
        self.size = 0
        self.cursor = 0
        self.total_added = 0

    def __len__(self) -> int:
        return self.size

    def add(self, sample: Sample) -> None:
        k = self.cursor
        for name in FIELDS:
            self._data[name][k] = getattr(sample, name)
        for name in self.optional:
            self._data[name][k] = 0.0
        self.cursor = (k + 1) % self.capacity
        self.size = min(self.size + 1, self.capacity)
        self.total_added += 1

    def add_batch(self, arrays: dict[str, np.ndarray]) -> None:
        """Append rows: one array per field of :attr:`fields` (and of :attr:`optional`, where there is one),
        all with the same first axis; other arrays are not kept."""
        n = len(arrays["value"])
        if n == 0:
            return
        if n > self.capacity:
            arrays = {k: v[n - self.capacity:] for k, v in arrays.items()}
            self.total_added += n - self.capacity
            n = self.capacity
        idx = (self.cursor + np.arange(n)) % self.capacity
        for name in self.fields:
            self._data[name][idx] = arrays[name]
        for name in self.optional:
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

    def rows(self) -> dict[str, np.ndarray]:
        """Every row held, oldest first."""
        order = (self.cursor + np.arange(self.size)) % self.capacity if self.size == self.capacity \
            else np.arange(self.size)
        return {name: arr[order] for name, arr in self._data.items()}

    def state_dict(self) -> dict:
        """Plain arrays and numbers (for a checkpoint)."""
        p = self.prefix
        out = {f"{p}.{k}": v[: self.size].copy() for k, v in self._data.items()}
        out.update({f"{p}.size": self.size, f"{p}.cursor": self.cursor, f"{p}.total_added": self.total_added})
        return out

    def load_state_dict(self, state: dict) -> None:
        p = self.prefix
        size = int(state[f"{p}.size"])
        if size > self.capacity:
            raise ValueError(f"checkpoint holds {size} samples, more than the capacity {self.capacity}")
        for k, arr in self._data.items():
            if k in self.optional and f"{p}.{k}" not in state:
                arr[:] = 0.0
                continue
            src = np.asarray(state[f"{p}.{k}"])
            if src.shape[1:] != arr.shape[1:]:
                raise ValueError(f"replay field {k} has shape {src.shape[1:]}, expected {arr.shape[1:]}")
            arr[:size] = src
        self.size = size
        self.cursor = int(state[f"{p}.cursor"])
        self.total_added = int(state[f"{p}.total_added"])
