"""Tiger (Kaelbling, Littman and Cassandra 1998), ending when a door opens.

A tiger sits behind the left or the right door. LISTEN costs 1 and hears the
tiger on its true side with probability ``accuracy`` (0.85); opening the door
without the tiger pays +10, opening the tiger's door costs 100, and either
ends the problem (the classic version resets instead; ending keeps exact
values easy to compute, which is what the tests want of it).

State row: ``[tiger]``, 0 = left, 1 = right. Observations: 0 heard left,
1 heard right, 2 nothing (after opening). The default policy listens; the
upper bound is 10 (open the right door now).
"""

from __future__ import annotations

import dataclasses

import numba as nb
import numpy as np

from leader.despot import importance
from leader.despot.episode import Problem
from leader.despot.model import Model

LISTEN = 0
OPEN_LEFT = 1
OPEN_RIGHT = 2
NUM_ACTIONS = 3
OBS_NONE = 2
REWARD_LISTEN = -1.0
REWARD_TREASURE = 10.0
REWARD_TIGER = -100.0


@nb.njit(cache=True)
def step(state, action, rand, data):
    tiger = int(state[0])
    if action == LISTEN:
        accuracy = data[0][0]
        heard = tiger if rand < accuracy else 1 - tiger
        return REWARD_LISTEN, np.int64(heard), False
    opened = action - OPEN_LEFT  # 0 left, 1 right
    reward = REWARD_TIGER if opened == tiger else REWARD_TREASURE
    return reward, np.int64(OBS_NONE), True


@nb.njit(cache=True)
def default_action(state, depth, rand, data):
    return LISTEN


@nb.njit(cache=True)
def upper_bound(state, depth, discount, data):
    return REWARD_TREASURE


def make_model(accuracy: float = 0.85) -> Model:
    """The Tiger model with listening ``accuracy`` in (0.5, 1]."""
    if not 0.5 < accuracy <= 1.0:
        raise ValueError(f"accuracy must lie in (0.5, 1], got {accuracy}")
    return Model(
        name="tiger",
        num_actions=NUM_ACTIONS,
        state_dim=1,
        step=step,
        default_action=default_action,
        upper_bound=upper_bound,
        data=(np.array([accuracy]),),
    )


@dataclasses.dataclass(frozen=True)
class TigerBelief:
    """Exact belief: the probability that the tiger is on the right."""

    right: float
    accuracy: float = 0.85

    def distribution(self) -> np.ndarray:
        """(1, 2) p over the tiger's side, as :func:`importance.sample_independent` takes it."""
        return np.array([[1.0 - self.right, self.right]])

    def sample(self, num, rng, proposal=None):
        """Rows [tiger] drawn from ``proposal`` ((1, 2), or None for the belief)."""
        values, weights = importance.sample_independent(self.distribution(), num, rng, proposal)
        return values.astype(np.float64), weights

    def update(self, action, obs):
        if action != LISTEN:
            return self
        like_right = self.accuracy if obs == 1 else 1.0 - self.accuracy
        like_left = 1.0 - like_right
        num = like_right * self.right
        return dataclasses.replace(self, right=num / (num + like_left * (1.0 - self.right)))


def make_problem(accuracy: float = 0.85, max_steps: int = 20) -> Problem:
    """Episodes of Tiger: the tiger's side uniform, the belief uniform."""
    model = make_model(accuracy)

    def initial(rng: np.random.Generator):
        state = np.array([float(rng.integers(2))])
        return state, TigerBelief(0.5, accuracy)

    return Problem(name="tiger", model=model, discount=0.95, max_steps=max_steps,
                   initial=initial)
