"""A learning signal read off the closed loop: counterfactual attentions scored by short rollouts.

The paper's signal is V-hat, the value IS-DESPOT's search gives the root
under the attention q. On the contested set it points the wrong way
(:mod:`leader.evaluation.alignment`: the attentions of the lowest V-hat are
the least safe in the closed loop). This module scores an attention by what
it does instead: from one decision's world state, the episode is forked
(:meth:`leader.driving.loop.Episode.fork`) once per candidate, and each fork
drives ``horizon`` decisions of the closed loop, planner, belief and crowd
included. The score is what the fork got:

- ``ret``: its discounted return over the horizon (the paper's reward, the
  collision penalty included; discount the planner's, 0.95);
- ``at_fault`` and ``collisions``: the new collisions it caused, and all of them
  (:func:`leader.metrics.at_fault`);
- ``steps``: decisions it drove (fewer than the horizon where the episode ended).

Every fork starts from copies of the same world streams and the same planner
stream, so the candidates' scores differ by what the attention changed, not
by the draws: two forks with the same attention score the same, bit for bit.

A candidate is an attention to drive the whole horizon with (``policy``: a
hand-made rule, the measurement of :func:`leader.evaluation.alignment.rollouts_at_decisions`),
or one q at the first decision followed by another attention
(:class:`FirstThen`: the signal for one decision of a learned generator, the
generator's own attention after it).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class RolloutConfig:
    """How a candidate is scored.

    Attributes:
        horizon: decisions each fork drives (3 per second).
        discount: per-decision discount of the return, in (0, 1].
    """

    horizon: int = 12
    discount: float = 0.95

    def __post_init__(self):
        if self.horizon < 1:
            raise ValueError(f"horizon must be at least 1 decision, not {self.horizon}")
        if not 0.0 < self.discount <= 1.0:
            raise ValueError(f"discount must lie in (0, 1], not {self.discount}")


@dataclass(frozen=True)
class RolloutScore:
    """What one fork got over its horizon.

    Attributes:
        ret: discounted return.
        at_fault: new collisions that count against the ego.
        collisions: all new collisions.
        steps: decisions driven.
    """

    ret: float
    at_fault: int
    collisions: int
    steps: int

    def as_array(self) -> np.ndarray:
        """(4,) ret, at_fault, collisions, steps."""
        return np.array([self.ret, self.at_fault, self.collisions, self.steps], np.float64)


FIELDS = ("ret", "at_fault", "collisions", "steps")
"""The order of :meth:`RolloutScore.as_array`."""


class FirstThen:
    """The attention ``q`` at the first decision, then ``then``'s.

    ``q`` is (N, M), or with behaviours (N, M + B): the intention q, then the behaviour proposal.
    ``then`` is called at the first decision too (its answer unused), so an attention with a
    history (the learned generator's GRU) keeps the history it would have had.
    """

    name = "first-then"

    def __init__(self, q: np.ndarray, then, num_intentions: int):
        self.q = np.asarray(q, np.float64)
        self.then = then
        self.m = int(num_intentions)
        self.calls = 0
        behaviours = getattr(then, "behaviour_q", None) is not None
        if behaviours != (self.q.shape[1] > self.m):
            raise ValueError(f"FirstThen: q of shape {self.q.shape} over {self.m} intentions and an attention "
                             f"after it {'with' if behaviours else 'without'} behaviours: both or neither propose them")
        if behaviours:
            self.behaviour_q = self._behaviour_q
        if getattr(then, "attend", None) is not None:
            self.attend = self._attend

    def reset(self) -> None:
        """Nothing: a fork continues an episode."""

    def __call__(self, belief, obs):
        q = self.then(belief, obs)
        self.calls += 1
        return self.q[:, :self.m] if self.calls == 1 else q

    def _behaviour_q(self, behaviour_belief, obs):
        q = self.then.behaviour_q(behaviour_belief, obs)
        return self.q[:, self.m:] if self.calls == 1 else q

    def _attend(self, belief, behaviour_belief, obs):
        """Intentions and behaviours at once, for an attention that gives both in one call (the generator)."""
        q, q_beh = self.then.attend(belief, behaviour_belief, obs)
        self.calls += 1
        return (self.q[:, :self.m], self.q[:, self.m:]) if self.calls == 1 else (q, q_beh)


def rollout(episode, attention, config: RolloutConfig = RolloutConfig(),
            plan_rng: np.random.Generator | None = None) -> RolloutScore:
    """A fork of ``episode`` driven by ``attention`` for ``config.horizon`` decisions (fewer where
    the episode ends); ``episode`` itself is not stepped.

    ``plan_rng``: the fork's planner stream instead of a copy of the episode's (another sample
    of the search's noise from the same world state and world streams).
    """
    fork = episode.fork(attention)
    if plan_rng is not None:
        fork.plan_rng = plan_rng
    ret, at_fault, hits, steps, weight = 0.0, 0, 0, 0, 1.0
    while steps < config.horizon and not fork.done:
        rec = fork.step()
        ret += weight * rec.reward
        weight *= config.discount
        at_fault += rec.at_fault_collisions
        hits += rec.collisions
        steps += 1
    return RolloutScore(ret=float(ret), at_fault=int(at_fault), collisions=int(hits), steps=steps)


def scores(episode, attentions, config: RolloutConfig = RolloutConfig()) -> np.ndarray:
    """Each of ``attentions`` scored from ``episode``'s current state: candidates x :data:`FIELDS`.

    Every fork starts from the same world and planner streams, so the rows are paired.
    """
    return np.stack([rollout(episode, a, config).as_array() for a in attentions]) if attentions else \
        np.zeros((0, len(FIELDS)))


def critic_target(ret: float) -> float:
    """What the critic fits for a fork of return ``ret``: its cost, minus the return.

    The learner's generator lowers the critic's value, as the paper's lowers V-hat; on this
    signal lowering the cost is raising the closed-loop return, the direction that follows
    safety. (The sign is the one thing that tells the two signals' directions apart:
    ``tests/leader/test_synthetic_minimax.py`` fails with it flipped.)
    """
    return -float(ret)
