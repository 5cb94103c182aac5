"""The true-intention ceiling: IS-DESPOT told every observed agent's true intention.  EVALUATION ONLY.

A planner that knows the hidden intentions shows how much of DESPOT-Uniform's
collision rate is due to not knowing them: the room that any attention (and
any belief) can win. It plans with ``b = q =`` the one-hot truth, everything
else as DESPOT-Uniform (the same K scenarios, trials, depth, model); an agent
whose true path is not one of its valid candidates (so that the truth has no
column to sit in) keeps the belief's b and a uniform q, as DESPOT-Uniform
would give it.

It reads the truth through :func:`leader.evaluation.truth.true_intentions`,
the one evaluation-only path. The registry (:data:`leader.attention.PLANNERS`)
marks it ``evaluation_only``: :func:`leader.attention.make_attention` builds
it only for the evaluation, the commands other than ``leader eval`` and the
view do not offer it, and the learner never sees it. It is labelled a ceiling
in every table.
"""

from __future__ import annotations

import numpy as np

from leader.attention import normalise
from leader.driving.loop import Episode
from leader.evaluation.truth import true_intentions, true_yielding


class OracleAttention:
    """The ceiling's entry in the planner registry; the truth comes from :class:`OracleEpisode`, not from here.

    Called like an attention by a plain episode it refuses: a plain episode
    cannot give it the truth, and nothing else may.
    """

    name = "oracle"

    def __init__(self, seed: int = 0, checkpoint=None):
        del seed, checkpoint  # nothing random, nothing learned

    def reset(self) -> None:
        pass

    def __call__(self, belief: np.ndarray, obs) -> np.ndarray:
        raise RuntimeError("the oracle plans with the true intentions: it runs only in an OracleEpisode "
                           "(leader eval --planners oracle)")


def oracle_inputs(truth: np.ndarray, belief: np.ndarray, valid: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The ceiling's b and q from the one-hot truth.

    Args:
        truth: (N, M) one-hot true intention per agent (all-zero rows where it is unknown).
        belief: (N, M) the intention belief, used where the truth is unknown.
        valid: (N, M) bool, valid intentions of real agents.

    Returns:
        b, q: (N, M) each; the truth on rows where it is known, else the belief and a uniform q.
    """
    known = truth.any(axis=1, keepdims=True)
    b = np.where(known, truth, belief)
    q = np.where(known, truth, normalise(valid.astype(np.float64), valid))
    return b, q


class OracleEpisode(Episode):
    """The closed loop of the ceiling: the planner gets b = q = the true intentions."""

    def belief_and_attention(self, z):
        # The belief keeps running, so that agents without a known truth have one.
        belief = self.update_belief(z)
        return oracle_inputs(true_intentions(self), belief, z.path_valid & z.exo_valid[:, None])


class YieldingOracleAttention(OracleAttention):
    """The wider ceiling's registry entry (``oracle_yield``): the truth comes from :class:`YieldingOracleEpisode`."""

    name = "oracle_yield"

    def __call__(self, belief: np.ndarray, obs) -> np.ndarray:
        raise RuntimeError("the oracle plans with the true intentions: it runs only in a YieldingOracleEpisode "
                           "(leader eval --planners oracle_yield)")


class YieldingOracleEpisode(OracleEpisode):
    """The ceiling told the intentions and also which observed agents attend to the ego and how much of
    the avoidance they take on (``sees_ego``, ``ego_resp``): the room left once no hidden behaviour of
    the crowd is hidden from the planner. Evaluation only, as :class:`OracleEpisode`."""

    def model_yielding(self):
        # Read at the moment the decision observes, like the intentions (before the world step).
        return true_yielding(self)
