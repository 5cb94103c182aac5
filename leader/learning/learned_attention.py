"""The learned attention: the generator G, planning step by planning step, with its GRU history.

Implements the attention interface of :mod:`leader.attention`.
"""

from __future__ import annotations

import numpy as np
import torch

from leader.learning.encoding import encode_belief, encode_obs, intention_mask
from leader.learning.networks import Generator


class LearnedAttention:
    """q = G(b, z, eps), eps ~ N(0, I) from its own seeded stream (zeros if deterministic).

    q is the generator's output, its own attention mixed with the belief by
    ``generator.config.mix`` (:func:`leader.learning.networks.defensive_mixture`):
    the training actors and the evaluation plan with the same q.

    After each call, :attr:`h_before` holds the GRU state the step started from
    (what a replay sample stores).
    """

    name = "leader"

    def __init__(self, generator: Generator, seed: int = 0, deterministic: bool = False):
        self.generator = generator.eval()
        self.deterministic = deterministic
        self._seed = seed
        self.reset()

    def set_seed(self, seed: int) -> None:
        """The seed of the noise stream from the next :meth:`reset` on (actors use one per episode)."""
        self._seed = int(seed)

    def reset(self) -> None:
        self._noise = torch.Generator().manual_seed(self._seed)
        self.h = self.generator.initial_state()
        self.h_before = self.h

    def load_weights(self, weights: dict[str, np.ndarray]) -> None:
        """Refresh the generator's weights (what actors do between episodes)."""
        self.generator.load_state_dict({k: torch.from_numpy(np.asarray(v)) for k, v in weights.items()})

    @torch.no_grad()
    def __call__(self, belief: np.ndarray, obs) -> np.ndarray:
        cfg = self.generator.config
        if obs.path_valid.shape != (cfg.num_slots, cfg.num_intentions):
            raise ValueError(f"observation has {obs.path_valid.shape} slots x intentions, the generator "
                             f"was built for {(cfg.num_slots, cfg.num_intentions)}")
        b = torch.from_numpy(encode_belief(belief, obs))[None]
        z = torch.from_numpy(encode_obs(obs))[None]
        mask = torch.from_numpy(intention_mask(obs))[None]
        eps = (torch.zeros(1, cfg.noise_dim) if self.deterministic
               else torch.randn(1, cfg.noise_dim, generator=self._noise))
        self.h_before = self.h
        q, self.h = self.generator(b, z, eps, mask, self.h)
        return q[0].numpy().astype(np.float64)
