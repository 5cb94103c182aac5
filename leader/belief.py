"""The belief over exo-agents' intentions, updated by Bayes from their observed motion.

Independent per agent: a discrete distribution over the agent's candidate
paths. Each step, every intention predicts the agent's next pose; the observed
pose weighs each intention by a Gaussian likelihood in position error times
one in heading error, each floored so that no intention dies of one bad step.
Before each update a small share of the belief goes back to where it started
(``mix``), so a belief can recover from a wrong turn. A belief starts, and
restarts whenever the agent's set of candidate paths changes, at the crowd's
natural distribution over the candidates (``natural_prior``; the observation
carries it), which is where an agent's next intention is drawn from.

The settings were fitted to the simulator on the training routes
(``leader eval --diagnose belief-fit --split train``, ``docs/findings.md``):
the one-step errors of the true intention are heavy-tailed (cars: median
0.03 m, 99th percentile 0.46 m), so a narrow position width (0.05 m) with a
high floor (0.2) scores far better than the reference LEADER code's 5 deg /
0.1 m / 0.001 floor with a uniform start, which made the belief
over-confident (log-loss 0.31 against 0.12 on the same replayed steps).

Beliefs are keyed by the agent's stable id, so agents entering and leaving the
set of the 20 nearest keep their own belief and never swap rows.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class BeliefConfig:
    """Likelihood of the intention update (defaults fitted on the training routes; see the module).

    ``REFERENCE_BELIEF`` is the reference LEADER code's setting, which the
    project used before the fit.

    Attributes:
        sigma_heading: standard deviation of the heading error [rad].
        sigma_position: standard deviation of the position error [m].
        floor: lower bound of each likelihood factor (unitless, in (0, 1)).
        min_prob: no intention's probability drops below this after normalising.
        forget_after: drop the belief of an agent unseen for this many steps.
        natural_prior: start (and restart) an agent's belief at the crowd's
            natural distribution over its candidates where one is given
            (``prior`` of :meth:`IntentionBelief.update`); else uniform.
        mix: each step, before the update, move this share of the belief
            back to its start distribution (unitless, in [0, 1)): a belief
            can then recover from a wrong turn, and no run of correlated
            observations makes it certain.
    """

    sigma_heading: float = math.radians(20.0)
    sigma_position: float = 0.05
    floor: float = 0.2
    min_prob: float = 1e-4
    forget_after: int = 30
    natural_prior: bool = True
    mix: float = 0.02

    def __post_init__(self):
        if not (self.sigma_heading > 0 and self.sigma_position > 0):
            raise ValueError("sigmas must be positive")
        if not 0.0 < self.floor < 1.0:
            raise ValueError("floor must lie in (0, 1)")
        if not 0.0 <= self.min_prob < 0.1:
            raise ValueError("min_prob must lie in [0, 0.1)")
        if self.forget_after < 1:
            raise ValueError("forget_after must be at least 1")
        if not 0.0 <= self.mix < 1.0:
            raise ValueError("mix must lie in [0, 1)")


REFERENCE_BELIEF = BeliefConfig(sigma_heading=math.radians(5.0), sigma_position=0.1, floor=0.001,
                                natural_prior=False, mix=0.0)
"""The reference LEADER code's likelihood (sigma 5 deg and 0.1 m, floor 0.001), uniform start, no mixing."""


def likelihood(predicted: np.ndarray, observed: np.ndarray, config: BeliefConfig) -> np.ndarray:
    """Likelihood of an observed pose under each intention's prediction.

    Args:
        predicted: (..., M, 3) predicted (x [m], y [m], heading [rad]) per intention.
        observed: (..., 3) the observed pose.

    Returns:
        (..., M) likelihoods (unnormalised).
    """
    d = predicted[..., :2] - observed[..., None, :2]
    dist2 = np.einsum("...i,...i->...", d, d)
    dh = (predicted[..., 2] - observed[..., None, 2] + np.pi) % (2.0 * np.pi) - np.pi
    lp = np.maximum(np.exp(-0.5 * dist2 / config.sigma_position ** 2), config.floor)
    lh = np.maximum(np.exp(-0.5 * (dh / config.sigma_heading) ** 2), config.floor)
    return lp * lh


def bayes_update(prior: np.ndarray, lik: np.ndarray, valid: np.ndarray, min_prob: float = 0.0) -> np.ndarray:
    """Posterior over intentions: prior * likelihood, normalised over the valid ones.

    Args:
        prior: (..., M) probabilities, zero on invalid intentions.
        lik: (..., M) likelihoods.
        valid: (..., M) bool, which intentions exist.
        min_prob: floor each valid probability at this before renormalising.
    """
    post = np.where(valid, prior * lik, 0.0)
    total = post.sum(axis=-1, keepdims=True)
    # All mass lost (cannot happen with a positive floor, but stay safe): restart.
    uniform = valid / np.maximum(valid.sum(axis=-1, keepdims=True), 1)
    post = np.where(total > 0.0, post / np.where(total > 0.0, total, 1.0), uniform)
    if min_prob > 0.0:
        post = np.where(valid, np.maximum(post, min_prob), 0.0)
        post = post / np.maximum(post.sum(axis=-1, keepdims=True), 1e-300)
    return post


def start_distribution(valid: np.ndarray, prior: np.ndarray | None, min_prob: float = 0.0) -> np.ndarray:
    """An agent's belief before any observation: ``prior`` on its valid intentions, or uniform.

    Args:
        valid: (M,) bool, which intentions exist (at least one).
        prior: (M,) non-negative weights, or None for uniform.
        min_prob: floor of each valid intention's probability.
    """
    valid = np.asarray(valid, dtype=bool)
    uniform = valid / valid.sum()
    if prior is None:
        return uniform
    p = np.where(valid, np.maximum(np.asarray(prior, dtype=np.float64), 0.0), 0.0)
    if not p.sum() > 0.0:
        return uniform
    return bayes_update(p, np.ones_like(p), valid, min_prob)


class IntentionBelief:
    """Beliefs over the intentions of the agents around the ego.

    Use: each step call :meth:`update` with the agents observed now; it returns
    their beliefs, row for row. Between steps it keeps, per agent id, the
    belief and the per-intention prediction of the next pose.
    """

    def __init__(self, num_intentions_max: int, config: BeliefConfig | None = None):
        self.num_intentions_max = int(num_intentions_max)
        self.config = config or BeliefConfig()
        self._probs: dict[int, np.ndarray] = {}
        self._start: dict[int, np.ndarray] = {}
        self._version: dict[int, int] = {}
        self._prediction: dict[int, np.ndarray] = {}
        self._last_seen: dict[int, int] = {}
        self._step = 0

    def reset(self) -> None:
        self._probs.clear()
        self._start.clear()
        self._version.clear()
        self._prediction.clear()
        self._last_seen.clear()
        self._step = 0

    def update(self, ids, versions, valid, observed, next_prediction=None, prior=None) -> np.ndarray:
        """Fold in one step of observations.

        Args:
            ids: (N,) stable agent ids (negative: empty slot).
            versions: (N,) version of each agent's candidate set; a change
                restarts its belief.
            valid: (N, M) bool, which of the agent's intentions exist.
            observed: (N, 3) observed pose (x, y, heading) now.
            next_prediction: (N, M, 3) each intention's prediction of the
                agent's pose at the next step, made from the observation now;
                or None, and give it with :meth:`predict` once known (it may
                depend on the ego's next action).
            prior: (N, M) the crowd's natural distribution over each agent's
                candidates, or None; read where the config's
                ``natural_prior`` is set, when a belief starts.

        Returns:
            (N, M) beliefs, zero on invalid intentions and empty slots.
        """
        ids = np.asarray(ids, dtype=np.int64)
        valid = np.asarray(valid, dtype=bool)
        observed = np.asarray(observed, dtype=np.float64)
        if next_prediction is not None:
            next_prediction = np.asarray(next_prediction, dtype=np.float64)
        use_prior = self.config.natural_prior and prior is not None
        if use_prior:
            prior = np.asarray(prior, dtype=np.float64)
        n, m = valid.shape
        if m != self.num_intentions_max:
            raise ValueError(f"valid has {m} intentions per agent, expected {self.num_intentions_max}")
        out = np.zeros((n, m))
        for k in range(n):
            aid = int(ids[k])
            if aid < 0 or not valid[k].any():
                continue
            version = int(versions[k])
            if aid in self._probs and self._version[aid] == version and aid in self._prediction:
                lik = likelihood(self._prediction[aid], observed[k], self.config)
                before = self._probs[aid]
                if self.config.mix > 0.0:
                    before = (1.0 - self.config.mix) * before + self.config.mix * self._start[aid]
                probs = bayes_update(before, lik, valid[k], self.config.min_prob)
            elif aid in self._probs and self._version[aid] == version:
                probs = self._probs[aid]  # no prediction to score this step against: keep it
            else:
                probs = self._start[aid] = start_distribution(valid[k], prior[k] if use_prior else None,
                                                              self.config.min_prob)
            self._probs[aid] = probs
            self._version[aid] = version
            if next_prediction is None:
                self._prediction.pop(aid, None)
            else:
                self._prediction[aid] = next_prediction[k].copy()
            self._last_seen[aid] = self._step
            out[k] = probs
        self._step += 1
        for aid in [a for a, t in self._last_seen.items() if self._step - t > self.config.forget_after]:
            for store in (self._probs, self._start, self._version, self._prediction, self._last_seen):
                store.pop(aid, None)
        return out

    def predict(self, ids, next_prediction) -> None:
        """Store each agent's per-intention prediction of its next pose.

        Args:
            ids: (N,) agent ids, as given to the last :meth:`update`.
            next_prediction: (N, M, 3) predicted (x, y, heading) per intention.
        """
        next_prediction = np.asarray(next_prediction, dtype=np.float64)
        for k, aid in enumerate(np.asarray(ids, dtype=np.int64)):
            if aid >= 0 and int(aid) in self._probs:
                self._prediction[int(aid)] = next_prediction[k].copy()
