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

    A generator that attends over the agents' behaviours too (``config.num_behaviours``)
    is asked for both at once, :meth:`attend` (b, behaviour belief, z) -> (q, behaviour
    proposal), and has a ``behaviour_q`` (the episode keeps a behaviour belief for such an
    attention); otherwise ``behaviour_q`` is None.
    """

    name = "leader"

    def __init__(self, generator: Generator, seed: int = 0, deterministic: bool = False):
        self.generator = generator.eval()
        self.deterministic = deterministic
        self._seed = seed
        self.behaviour_q = self._behaviour_q if generator.config.num_behaviours else None
        self.reset()

    def set_seed(self, seed: int) -> None:
        """The seed of the noise stream from the next :meth:`reset` on (actors use one per episode)."""
        self._seed = int(seed)

    def reset(self) -> None:
        self._noise = torch.Generator().manual_seed(self._seed)
        self.h = self.generator.initial_state()
        self.h_before = self.h
        self.last_behaviour_q = None

    @torch.no_grad()
    def __call__(self, belief: np.ndarray, obs) -> np.ndarray:
        """q (N, M) for belief b (N, M) and observation z."""
        if self.behaviour_q is not None:
            raise ValueError("this generator attends over behaviours too: ask it with attend(b, behaviour "
                             "belief, z)")
        return self._forward(belief, obs, None)

    def attend(self, belief: np.ndarray, behaviour_belief: np.ndarray, obs) -> tuple[np.ndarray, np.ndarray]:
        """(q (N, M), behaviour proposal (N, B)) for the beliefs over intentions and behaviours."""
        if self.behaviour_q is None:
            return self._forward(belief, obs, None), None
        joint = self._forward(belief, obs, behaviour_belief)
        m = self.generator.config.num_intentions
        return joint[:, :m], joint[:, m:]

    def _behaviour_q(self, behaviour_belief: np.ndarray, obs) -> np.ndarray:
        """The proposal over behaviours of the last :meth:`attend`, which computes it with q (an episode
        asks :meth:`attend`; this is what says that the attention attends over behaviours)."""
        return self.last_behaviour_q

    @torch.no_grad()
    def _forward(self, belief, obs, behaviour_belief) -> np.ndarray:
        cfg = self.generator.config
        if obs.path_valid.shape != (cfg.num_slots, cfg.num_intentions):
            raise ValueError(f"observation has {obs.path_valid.shape} slots x intentions, the generator "
                             f"was built for {(cfg.num_slots, cfg.num_intentions)}")
        b = torch.from_numpy(encode_belief(belief, obs, behaviour_belief))[None]
        z = torch.from_numpy(encode_obs(obs))[None]
        mask = torch.from_numpy(intention_mask(obs, cfg.num_behaviours))[None]
        eps = (torch.zeros(1, cfg.noise_dim) if self.deterministic
               else torch.randn(1, cfg.noise_dim, generator=self._noise))
        self.h_before = self.h
        q, self.h = self.generator(b, z, eps, mask, self.h)
        q = q[0].numpy().astype(np.float64)
        self.last_behaviour_q = q[:, cfg.num_intentions:] if cfg.num_behaviours else None
        return q
